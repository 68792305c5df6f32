"""The SFA (spike-firing approximation) neuron and the layers that consume its spikes.

Training uses one integer activation per neuron, S = round(clip(x, 0, T)), with a
straight-through gradient (paper §3.2). Round half up, with the gradient passed inside [0, T]
including the boundaries, is our choice: SDT-V3's `MultiSpike` rounds half to even
(torch.round) and its older neuron, like SpikeFET-base's, rounds half up. The neuron emits
S / T so that the next layer computes (1/T)·W·S, the paper's X^{l+1}.

At inference the same count can be *unfolded* into T binary spike steps b_t = 1[S >= t];
every spike-fed layer then runs on 0/1 tensors only and its T partial results are averaged:
mean_t(W·b_t + bias) = W·S/T + bias. That is the spike-driven mode: it gives the same maps
as integer mode up to float summation order, and it is what makes the energy estimate honest.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Iterator

import torch
from torch import Tensor, nn


class _QuantizeSTE(torch.autograd.Function):
    """One fused op for training: saves a boolean mask instead of clamp's graph, which makes
    the neuron's backward a single multiply (the neuron is a fifth of a CPU training step)."""

    @staticmethod
    def forward(ctx, x: Tensor, levels: int) -> Tensor:  # type: ignore[override]
        inside = (x >= 0.0) & (x <= float(levels))
        ctx.save_for_backward(inside)
        ctx.scale = 1.0 / levels
        return torch.floor(x.clamp(0.0, float(levels)) + 0.5).div_(levels)

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor, None]:  # type: ignore[override]
        (inside,) = ctx.saved_tensors
        return grad * inside * ctx.scale, None


def quantize_spikes(x: Tensor, levels: int) -> Tensor:
    """floor(clamp(x, 0, levels) + 0.5) / levels, with a straight-through gradient inside [0, levels]
    (1/levels on [0, T] including the boundaries, 0 outside: clamp's gradient, scaled)."""
    if torch.is_grad_enabled() and x.requires_grad:
        return _QuantizeSTE.apply(x, levels)
    return torch.floor(x.clamp(0.0, float(levels)) + 0.5) / levels


class MultiSpike(nn.Module):
    """SFA neuron: integer spike count in [0, T], emitted normalised by T (values k/T).

    Stateless (no membrane, no leak); T is the integer range and the number of virtual steps.
    """

    def __init__(self, levels: int = 4) -> None:
        super().__init__()
        self.levels = int(levels)

    def forward(self, x: Tensor) -> Tensor:
        return quantize_spikes(x, self.levels)

    def extra_repr(self) -> str:
        return f"levels={self.levels}"


def unfold_spikes(normalised: Tensor, levels: int) -> Tensor:
    """[B, ...] spike counts / T -> [T*B, ...] binary steps b_t = 1[count >= t], t = 1..T, step-major."""
    counts = normalised * levels  # exact: the input holds k / levels for small integers k
    steps = torch.arange(1, levels + 1, device=normalised.device, dtype=normalised.dtype)
    steps = steps.view(levels, *([1] * normalised.dim()))
    return (counts.unsqueeze(0) >= steps).to(normalised.dtype).flatten(0, 1)


def fold_steps(per_step: Tensor, levels: int) -> Tensor:
    """[T*B, ...] per-step layer outputs -> [B, ...] their mean over the T steps."""
    return per_step.unflatten(0, (levels, -1)).mean(0)


class SpikeConsumer(nn.Module):
    """Base of every module that feeds neuron output into weights; knows the inference mode.

    `unfold` False: integer mode (one pass on counts / T). True: spike mode (T passes on 0/1).
    """

    unfold: bool = False

    def spike_layer(self, layer: nn.Module, spikes: Tensor, levels: int) -> Tensor:
        """Apply `layer` (conv or linear) to a neuron's output in the current mode."""
        if not self.unfold:
            return layer(spikes)
        return fold_steps(layer(unfold_spikes(spikes, levels)), levels)


class SpikeConv(SpikeConsumer):
    """MultiSpike -> conv (2-D or 1-D). The unit of every spike-fed conv in the network."""

    def __init__(
        self,
        in_ch: int,
        out_ch: int,
        kernel_size: int = 1,
        stride: int = 1,
        padding: int = 0,
        groups: int = 1,
        bias: bool = False,
        levels: int = 4,
        dims: int = 2,
    ) -> None:
        super().__init__()
        self.levels = levels
        self.neuron = MultiSpike(levels)
        conv_cls = nn.Conv2d if dims == 2 else nn.Conv1d
        self.conv = conv_cls(in_ch, out_ch, kernel_size, stride=stride, padding=padding, groups=groups, bias=bias)
        self.conv.spike_input = True  # read by the energy counter and the spike-mode test

    def forward(self, x: Tensor) -> Tensor:
        return self.spike_layer(self.conv, self.neuron(x), self.levels)


def set_spike_mode(model: nn.Module, unfold: bool) -> None:
    """Switch every spike consumer of `model` between integer mode and binary spike steps."""
    for module in model.modules():
        if isinstance(module, SpikeConsumer):
            module.unfold = bool(unfold)


class FiringRateProbe:
    """Forward hooks on every MultiSpike: mean firing rate per neuron module.

    The rate is mean(count) / T per virtual step (as SDT-V3's and SpikeFET's firing-rate
    hooks compute it), i.e. the mean of the
    neuron's normalised output; a non-zero ratio would undercount multi-spikes.
    Use as a context manager; rates are averaged over every forward seen.
    """

    def __init__(self, model: nn.Module) -> None:
        self.model = model
        self._sums: dict[str, float] = defaultdict(float)
        self._counts: dict[str, int] = defaultdict(int)
        self._handles: list[torch.utils.hooks.RemovableHandle] = []

    def __enter__(self) -> "FiringRateProbe":
        for name, module in self.model.named_modules():
            if isinstance(module, MultiSpike):
                self._handles.append(module.register_forward_hook(self._make_hook(name)))
        return self

    def __exit__(self, *exc: object) -> None:
        for handle in self._handles:
            handle.remove()
        self._handles.clear()

    def _make_hook(self, name: str):
        def hook(_module: nn.Module, _inputs: tuple, output: Tensor) -> None:
            self._sums[name] += float(output.detach().float().mean())
            self._counts[name] += 1

        return hook

    def rates(self) -> dict[str, float]:
        return {name: self._sums[name] / self._counts[name] for name in self._sums}

    def __iter__(self) -> Iterator[tuple[str, float]]:
        return iter(self.rates().items())
