"""Theoretical energy per frame (paper §4; the SDT-V1/V2/V3 formula with Horowitz's 45 nm
E_MAC = 4.6 pJ and E_AC = 0.9 pJ), from MACs and measured firing rates. Charging the stem and
the head's final 1x1 convs as MACs, once, and the attention products in the order computed, is
our reading where the paper does not say.

  E_SNN = sum over spike-fed layers of T · fr · MACs · E_AC   (accumulates on binary spikes)
        + sum over real-input layers (stem, head's final 1x1 convs) of MACs · E_MAC
        + attention products K^T·V and Q·(K^T V), charged as T · fr(left operand) · MACs · E_AC
  E_ANN = E_MAC · all MACs (the same network run densely)

fr is the firing rate of the spike tensor a layer consumes: mean(count)/T per virtual step.
MACs are counted by forward hooks on the real tensors, so they follow whatever resolution
the model runs at (the 256x384 RPM canvas for STATrack).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass, field

import torch
from torch import Tensor, nn

from .backbone import SpikeLinearAttention
from .model import STATrack

E_MAC_PJ = 4.6
E_AC_PJ = 0.9


@dataclass
class LayerEnergy:
    name: str
    kind: str  # "spike" (AC on spikes), "mac" (real-valued input), "attention" (spike products)
    macs: int
    firing_rate: float
    energy_mj: float


@dataclass
class EnergyReport:
    model: str
    params: int
    frames: int
    spike_levels: int
    macs: int
    energy_mj: float
    ann_energy_mj: float
    mean_firing_rate: float
    layers: list[LayerEnergy] = field(default_factory=list)
    neuron_firing_rates: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        data = asdict(self)
        data["energy_ratio_ann_over_snn"] = self.ann_energy_mj / self.energy_mj if self.energy_mj else None
        return data


def conv_macs(module: nn.Module, output: Tensor) -> int:
    """MACs per sample of a Conv1d/Conv2d: output elements x (C_in / groups) x kernel area.

    In spike mode the batch axis holds T steps per sample; this is then the MACs of one step,
    which the energy formula multiplies by T.
    """
    kernel = 1
    for k in module.kernel_size:
        kernel *= int(k)
    per_sample = output.numel() // output.shape[0]
    return int(per_sample * (module.in_channels // module.groups) * kernel)


class EnergyMeter:
    """Hooks that count MACs and firing rates while the model runs (either inference mode)."""

    def __init__(self, model: STATrack) -> None:
        self.model = model
        self.levels = model.config.spike_levels
        self._macs: dict[str, int] = {}
        self._kind: dict[str, str] = {}
        self._rate_sum: dict[str, float] = defaultdict(float)
        self._calls: dict[str, int] = defaultdict(int)
        self._handles: list = []
        self.frames = 0

    def __enter__(self) -> "EnergyMeter":
        self._unfolded = any(getattr(m, "unfold", False) for m in self.model.modules())
        for name, module in self.model.named_modules():
            if isinstance(module, (nn.Conv2d, nn.Conv1d)):
                self._handles.append(module.register_forward_hook(self._conv_hook(name)))
            elif isinstance(module, SpikeLinearAttention):
                self._handles.append(module.k_spike.register_forward_hook(self._product_hook(name + ".kv", module)))
                self._handles.append(module.q_spike.register_forward_hook(self._product_hook(name + ".qkv", module)))
        self._handles.append(self.model.register_forward_hook(self._count_frame))
        return self

    def __exit__(self, *exc: object) -> None:
        for h in self._handles:
            h.remove()
        self._handles.clear()

    def _count_frame(self, _m: nn.Module, inputs: tuple, _out: object) -> None:
        self.frames += int(inputs[0].shape[0])

    def _record(self, name: str, kind: str, macs: int, rate: float, weight: int) -> None:
        self._macs[name] = macs
        self._kind[name] = kind
        self._rate_sum[name] += rate * weight
        self._calls[name] += weight

    def _conv_hook(self, name: str):
        def hook(module: nn.Module, inputs: tuple, output: Tensor) -> None:
            x = inputs[0]
            spike_fed = bool(getattr(module, "spike_input", False))
            # In spike mode the batch holds T binary steps per sample; MACs are per sample either way.
            batch = x.shape[0] // self.levels if (spike_fed and self._unfolded) else x.shape[0]
            rate = float(x.detach().float().mean()) if spike_fed else 1.0
            self._record(name, "spike" if spike_fed else "mac", conv_macs(module, output), rate, batch)

        return hook

    def _product_hook(self, name: str, attn: SpikeLinearAttention):
        def hook(_module: nn.Module, _inputs: tuple, output: Tensor) -> None:
            b, _, h, w = output.shape
            n = h * w
            dk = attn.dim // attn.num_heads
            dv = attn.v_conv.out_channels // attn.num_heads
            macs = attn.num_heads * n * dk * dv  # K^T·V, and again Q·(K^T V)
            self._record(name, "attention", macs, float(output.detach().float().mean()), b)

        return hook

    def report(self, neuron_rates: dict[str, float] | None = None) -> EnergyReport:
        layers: list[LayerEnergy] = []
        total_macs, snn_pj = 0, 0.0
        for name, macs in self._macs.items():
            kind = self._kind[name]
            rate = self._rate_sum[name] / max(self._calls[name], 1)
            if kind == "mac":
                pj = macs * E_MAC_PJ
            else:
                pj = self.levels * rate * macs * E_AC_PJ
            layers.append(LayerEnergy(name, kind, macs, rate, pj * 1e-9))
            total_macs += macs
            snn_pj += pj
        spike_layers = [layer for layer in layers if layer.kind != "mac"]
        mean_rate = sum(layer.firing_rate for layer in spike_layers) / max(len(spike_layers), 1)
        return EnergyReport(
            model=self.model.config.name, params=self.model.num_parameters(), frames=self.frames,
            spike_levels=self.levels, macs=total_macs, energy_mj=snn_pj * 1e-9,
            ann_energy_mj=total_macs * E_MAC_PJ * 1e-9, mean_firing_rate=mean_rate, layers=layers,
            neuron_firing_rates=dict(neuron_rates or {}),
        )


def random_inputs(model: STATrack, batch: int, generator: torch.Generator) -> tuple[Tensor, Tensor, Tensor]:
    """Uniform random RGB crops, ImageNet-normalised: a firing-rate probe with no data at hand."""
    from .runtime import IMAGENET_MEAN, IMAGENET_STD

    t = model.config.template_size
    mean = torch.from_numpy(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.from_numpy(IMAGENET_STD).view(1, 3, 1, 1)

    def img(size: int) -> Tensor:
        return (torch.rand(batch, 3, size, size, generator=generator) - mean) / std

    return img(t), img(t), img(2 * t)
