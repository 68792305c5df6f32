"""conv -> BatchNorm -> neuron as one int8 conv that writes spike counts: exact by thresholds.

On the grid (`tracker.grid`) a spike-fed conv's output is acc * unit + bias for an integer
acc (the int32 sum of count x code), and everything after it up to the next neuron,
BatchNorm then round(clip(., 0, T)), is a monotone function of that one integer per channel.
So the reference's spike count is a step function of acc with at most T steps: count(acc) =
#{k : acc >= t_k} for per-channel integer thresholds t_1..t_T (for a negative BatchNorm scale
the sum is negated first). The thresholds are found here by evaluating the reference's own ops
(`F.batch_norm`, `quantize_spikes`) on integer sums, so they hold whatever ATen's arithmetic
is; a oneDNN int8 conv with uint8 output then reproduces count(acc) if its epilogue
rne(clip(acc * S + B, 0, T)) crosses each k - 1/2 between t_k - 1 and t_k. `fit_count_line`
picks S and B (fp32) with the widest margin and checks that margin against fp32 rounding, so
the fused conv gives the reference's counts bit for bit, without BatchNorm or neuron passes.

A layer whose line has too small a margin is reported (None) and runs unfused.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .grid import grid_codes, grid_step
from .spiking import quantize_spikes

FP32_EPS = 2.0**-24
SLOPE_OCTAVES = 8  # slopes tried from 2^-8 to 2^8 times the reference's own slope
SLOPE_CANDIDATES = 257  # 16 per octave; the ternary search refines between neighbours
REFINE_STEPS = 60
ROUNDING_SAFETY = 4  # required margin, in units of 2^-24 x the epilogue's largest operand: twice its error bound


@dataclass(frozen=True)
class CountLine:
    """The fused conv's parameters: codes (sign-folded), and per channel the fp32 slope S per
    unit of acc and offset B of rne(clip(acc * S + B, 0, T))."""

    codes: Tensor  # int8, [O, I, kh, kw] (or 1-D kernel), negated where the BatchNorm scale is negative
    slope: Tensor  # fp32 [O], > 0
    offset: Tensor  # fp32 [O]
    margin: float  # smallest distance of a crossing from an integer sum, in units of acc


def _acc_range(codes: Tensor, levels: int) -> tuple[Tensor, Tensor]:
    """Per output channel the smallest and largest possible sum of count x code (counts in [0, T];
    zero padding only drops terms, so every sum lies in this range)."""
    flat = codes.flatten(1).to(torch.int64)
    return levels * flat.clamp(max=0).sum(1), levels * flat.clamp(min=0).sum(1)


def reference_counts(acc: Tensor, unit: Tensor, bias: Tensor | None, bn: nn.modules.batchnorm._BatchNorm,
                     levels: int) -> Tensor:
    """The reference's spike count after conv -> `bn` -> neuron for integer sums `acc` [C, N]:
    x = acc * unit (+ bias) is exact in fp32 on the grid, then ATen's BatchNorm and the neuron."""
    x = acc.to(torch.float64) * unit.to(torch.float64)[:, None]
    if bias is not None:
        x = x + bias.to(torch.float64)[:, None]
    x = x.to(torch.float32).unsqueeze(0)  # [1, C, N]: exact, a multiple of unit below 2^24 units
    y = F.batch_norm(x, bn.running_mean, bn.running_var, bn.weight, bn.bias, False, 0.0, bn.eps)
    return torch.round(quantize_spikes(y, levels) * levels)[0].to(torch.int64)


def _bn_weight(bn: nn.modules.batchnorm._BatchNorm, like: Tensor) -> Tensor:
    """BatchNorm's per-channel scale gamma (1 without affine terms)."""
    return bn.weight.detach() if bn.weight is not None else torch.ones_like(like)


def count_thresholds(conv: nn.Module, bn: nn.modules.batchnorm._BatchNorm, levels: int
                     ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """(codes with the BatchNorm sign folded in, sign [O], thresholds t [O, T], lo [O], hi [O]):
    with the sign-folded sums a in [lo, hi], the reference count is #{k : a >= t_k}; t_k = hi + 1
    for a count never reached. Found by bisection on the reference's own ops."""
    codes, step, _ = grid_codes(conv, levels)
    unit = step / levels
    sign = torch.where(_bn_weight(bn, step) < 0, -1, 1).to(torch.int64)
    codes = (codes.to(torch.int64) * sign.view(-1, *([1] * (codes.dim() - 1)))).to(torch.int8)
    lo, hi = _acc_range(codes, levels)
    bias = conv.bias.detach().float() if conv.bias is not None else None
    k = torch.arange(1, levels + 1, dtype=torch.int64)[None, :]
    left = lo[:, None].expand(-1, levels).clone()
    right = (hi + 1)[:, None].expand(-1, levels).clone()
    with torch.no_grad():
        while bool((left < right).any()):
            mid = torch.div(left + right, 2, rounding_mode="floor")
            counts = reference_counts(mid.clamp(max=hi[:, None]) * sign[:, None], unit, bias, bn, levels)
            reached = (counts >= k) & (mid <= hi[:, None])
            active = left < right
            right = torch.where(active & reached, mid, right)
            left = torch.where(active & ~reached, mid + 1, left)
    return codes, sign, left, lo, hi


def _bounds(t: Tensor, lo: Tensor, hi: Tensor, slope: Tensor, levels: int) -> tuple[Tensor, Tensor]:
    """For slopes [O, S]: the lowest and highest offset B that put every crossing k - 1/2 of
    a * S + B strictly between t_k - 1 and t_k (float64; -inf / inf where no such bound)."""
    half = torch.arange(1, levels + 1, dtype=torch.float64) - 0.5  # [T]
    t = t.to(torch.float64)[:, None, :]  # [O, 1, T]
    s = slope[:, :, None]  # [O, S, 1]
    has_lower = (t <= hi.to(torch.float64)[:, None, None])  # count k reached inside the range
    has_upper = (t - 1 >= lo.to(torch.float64)[:, None, None])  # some sum below t_k exists
    lower = torch.where(has_lower, half - t * s, -torch.inf).amax(-1)
    upper = torch.where(has_upper, half - (t - 1) * s, torch.inf).amin(-1)
    return lower, upper


def _objective(t: Tensor, lo: Tensor, hi: Tensor, slopes: Tensor, levels: int) -> Tensor:
    """How safe the best line of each slope is: its margin (half the feasible offset interval,
    0.5 where only one side constrains) over the size of the epilogue's operands, which sets
    its fp32 error (`fit_count_line`'s check). Negative where no offset puts every crossing
    between its integer sums."""
    lower, upper = _bounds(t, lo, hi, slopes, levels)
    both = torch.isfinite(lower) & torch.isfinite(upper)
    width = torch.where(both, (upper - lower) / 2, torch.full_like(lower, 0.5))
    return width / _extent(lo, hi, slopes, _offsets(lower, upper), levels)


def _extent(lo: Tensor, hi: Tensor, slope: Tensor, offset: Tensor, levels: int) -> Tensor:
    """The largest operand of fl(fl(acc * S) + B) over the channel's sums (plus the clip range):
    oneDNN's epilogue errs by at most 2^-24 (2 |acc S| + |B|) <= 2^-23 x this."""
    reach = torch.maximum(lo.abs(), hi.abs()).double()
    if slope.dim() == 2:
        reach = reach[:, None]
    return reach * slope.double() + offset.double().abs() + levels + 1


def _offsets(lower: Tensor, upper: Tensor) -> Tensor:
    both = torch.isfinite(lower) & torch.isfinite(upper)
    return torch.where(both, (lower + upper) / 2, torch.where(torch.isfinite(lower), lower + 0.5, upper - 0.5))


def _margins(t: Tensor, lo: Tensor, hi: Tensor, slope: Tensor, offset: Tensor, levels: int) -> Tensor:
    """Per channel, the smallest distance (in v units) of a * slope + offset from k - 1/2 at the
    sums next to each threshold, computed exactly in float64 (fp32 inputs)."""
    half = torch.arange(1, levels + 1, dtype=torch.float64) - 0.5
    t64 = t.to(torch.float64)
    s, b = slope.to(torch.float64)[:, None], offset.to(torch.float64)[:, None]
    below = torch.where(t - 1 >= lo[:, None], half - ((t64 - 1) * s + b), torch.inf)
    above = torch.where(t <= hi[:, None], (t64 * s + b) - half, torch.inf)
    return torch.minimum(below, above).amin(-1)


def fit_count_line(conv: nn.Module, bn: nn.modules.batchnorm._BatchNorm, levels: int) -> CountLine | None:
    """The fused conv for conv -> `bn` -> neuron, or None when no fp32 line has a margin safely
    above fp32 rounding for every channel (then the layer runs unfused)."""
    codes, _, t, lo, hi = count_thresholds(conv, bn, levels)  # checks the grid
    step = grid_step(conv.weight)
    bn_scale = (_bn_weight(bn, step).double() / torch.sqrt(bn.running_var.double() + bn.eps)).abs()
    base = (step.double() / levels * bn_scale).clamp_min(2.0**-40)  # the reference's slope per unit of acc
    # wide: a channel with one threshold inside its range is safest with a much steeper line
    factors = torch.logspace(-SLOPE_OCTAVES, SLOPE_OCTAVES, SLOPE_CANDIDATES, base=2.0, dtype=torch.float64)
    slopes = base[:, None] * factors[None, :]  # [O, S]
    best = _objective(t, lo, hi, slopes, levels).argmax(1)
    # refine between the best candidate's neighbours by ternary search: near a narrow feasible
    # range of slopes the operands hardly change and the margin is concave in the slope; the
    # better of the two candidates is kept, and the exact check below has the last word
    left = slopes.gather(1, (best - 1).clamp(min=0)[:, None])
    right = slopes.gather(1, (best + 1).clamp(max=SLOPE_CANDIDATES - 1)[:, None])
    for _ in range(REFINE_STEPS):
        a, b = left + (right - left) / 3, right - (right - left) / 3
        better_a = _objective(t, lo, hi, a, levels) >= _objective(t, lo, hi, b, levels)
        right, left = torch.where(better_a, b, right), torch.where(better_a, left, a)
    candidates = torch.cat([slopes.gather(1, best[:, None]), (left + right) / 2], 1)
    pick = _objective(t, lo, hi, candidates, levels).argmax(1, keepdim=True)
    slope32 = candidates.gather(1, pick).float()
    lower, upper = _bounds(t, lo, hi, slope32.double(), levels)  # centred for the fp32 slope itself
    slope32, offset32 = slope32[:, 0], _offsets(lower[:, 0], upper[:, 0]).float()
    margins = _margins(t, lo, hi, slope32, offset32, levels)
    if bool((margins <= ROUNDING_SAFETY * FP32_EPS * _extent(lo, hi, slope32, offset32, levels)).any()):
        return None
    return CountLine(codes=codes, slope=slope32, offset=offset32,
                     margin=float((margins / slope32.double()).min()))
