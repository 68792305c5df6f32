"""Weights on a power-of-two-scaled int8 grid: what makes an int8 inference path exact.

A spike-fed layer sums (spike count k / T) x (weight) products. With a float weight the sum
depends on the order a kernel adds in, so any other kernel (channels-last, bf16, int8, a
folded BatchNorm) changes the last bits, a neuron at a rounding boundary flips its count, and
the flip propagates through every later neuron layer. With w = q * 2^e (q an integer in
[-127, 127], e one exponent per output channel) and the bias a multiple of 2^e / T, each
product and the bias are integer multiples of the unit 2^e / T; while the sum stays below
2^24 units it is exact in fp32 in any order, and it equals the int32 sum of k * q that an
int8 kernel computes, scaled by the (exact) power of two. So a grid checkpoint has one
answer on every kernel, and `tracker.int8` can run it on AMX/VNNI int8 units bit for bit.

Only spike-fed convs (`spike_input`) are put on the grid: the stem conv sees RGB pixels and
the head's last 1x1 convs see BatchNorm outputs, so no grid would make their sums exact; every
path runs them the same way in fp32. BatchNorm is not folded into the weights, for the same
reason; the int8 path folds it into spike thresholds instead (`tracker.spike_thresholds`).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

INT8_MAX = 127
EXACT_UNITS = 2**24  # fp32 represents every integer multiple of a unit below this exactly


def spike_fed_convs(model: nn.Module) -> list[tuple[str, nn.Module]]:
    """(name, conv) for every conv whose input is a neuron's spike output."""
    return [(name, m) for name, m in model.named_modules()
            if isinstance(m, (nn.Conv1d, nn.Conv2d)) and getattr(m, "spike_input", False)]


def grid_step(weight: Tensor) -> Tensor:
    """Per output channel, the smallest power of two 2^e with max|w| <= 127 * 2^e; shape [O]."""
    amax = weight.detach().abs().flatten(1).amax(1).float().clamp_min(2.0**-60)
    return torch.pow(2.0, torch.ceil(torch.log2(amax / INT8_MAX)))


def _per_channel(step: Tensor, like: Tensor) -> Tensor:
    return step.view(-1, *([1] * (like.dim() - 1))).to(like.dtype)


def snap_weight(weight: Tensor) -> Tensor:
    """`weight` rounded onto its grid: round(w / 2^e) * 2^e, q clamped to [-127, 127]."""
    step = _per_channel(grid_step(weight), weight)
    return torch.round(weight / step).clamp(-INT8_MAX, INT8_MAX) * step


def grid_codes(conv: nn.Module, levels: int) -> tuple[Tensor, Tensor, Tensor | None]:
    """(int8 codes q, per-channel step 2^e, bias in units of 2^e / levels or None) of a conv
    already on the grid; raises GridError if it is not."""
    if levels < 1 or levels > 255 or levels & (levels - 1):
        raise GridError(f"the int8 grid needs a power-of-two neuron range T <= 128 (counts / T exact in fp32, "
                        f"counts in uint8), got T = {levels}")
    weight = conv.weight.detach().float()
    step = grid_step(weight)
    codes = weight / _per_channel(step, weight)
    if not torch.equal(codes, torch.round(codes)) or codes.abs().max() > INT8_MAX:
        raise GridError("weights are not on the int8 power-of-two grid")
    bias_units = None
    if conv.bias is not None:
        bias_units = conv.bias.detach().float() / (step / levels)
        if not torch.equal(bias_units, torch.round(bias_units)):
            raise GridError("bias is not a multiple of the grid unit 2^e / T")
    fan_in = weight[0].numel()
    worst = levels * INT8_MAX * fan_in + (0.0 if bias_units is None else float(bias_units.abs().max()))
    if worst >= EXACT_UNITS:
        raise GridError(f"a sum can reach {worst:.3g} units, beyond fp32's exact range (2^24)")
    return codes.to(torch.int8), step, bias_units


class GridError(ValueError):
    """A model that is not on the int8 grid was asked for something that needs it."""


@torch.no_grad()
def snap_to_grid_(model: nn.Module, levels: int) -> nn.Module:
    """Put every spike-fed conv of `model` on the grid, in place: weights to q * 2^e, biases to
    the nearest multiple of 2^e / levels. Returns `model`."""
    for _, conv in spike_fed_convs(model):
        conv.weight.copy_(snap_weight(conv.weight))
        if conv.bias is not None:
            unit = (grid_step(conv.weight) / levels).to(conv.bias.dtype)
            conv.bias.copy_(torch.round(conv.bias / unit) * unit)
    return model


def is_on_grid(model: nn.Module, levels: int) -> bool:
    """True when every spike-fed conv passes `grid_codes` (and there is at least one)."""
    convs = spike_fed_convs(model)
    if not convs:
        return False
    try:
        for _, conv in convs:
            grid_codes(conv, levels)
    except GridError:
        return False
    return True
