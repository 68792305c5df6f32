"""Inference-only transforms of a trained STATrack that keep its results: BatchNorm folded into
the preceding conv, channels-last memory, optional bf16 compute.

Folding: BN(conv(s)) = W'·s + b' with W' = W·γ/σ, b' = (b − μ)·γ/σ + β, σ = sqrt(var + eps).
It holds in spike mode too, since mean_t(W'·b_t + b') = W'·S/T + b'. The folded model differs
from the reference only by float rounding (a count can flip where a pre-activation sits
within rounding of a half-integer), which the exactness check measures on tracked boxes.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from .backbone import ConvBlock, DownSampling, SepConv, SpikeLinearAttention, SpikeMLP
from .head import _SpikeConvBN
from .model import STATrack
from .spiking import SpikeConv


def _conv_of(module: nn.Module) -> nn.Module:
    return module.conv if isinstance(module, SpikeConv) else module


def _pairs(module: nn.Module) -> list[tuple[nn.Module, nn.Module, str]]:
    """(conv, owner of the BN, BN attribute name) for each conv -> BN pair directly in `module`."""
    if isinstance(module, DownSampling):
        return [(_conv_of(module.conv), module, "bn")]
    if isinstance(module, SepConv):
        return [(module.pw1.conv, module, "bn1"), (module.dw.conv, module, "bn2"), (module.pw2.conv, module, "bn3")]
    if isinstance(module, (ConvBlock, SpikeMLP)):
        first, second = (module.conv1, module.conv2) if isinstance(module, ConvBlock) else (module.fc1, module.fc2)
        return [(first.conv, module, "bn1"), (second.conv, module, "bn2")]
    if isinstance(module, SpikeLinearAttention):
        return [(getattr(module, f"{k}_conv"), module, f"{k}_bn") for k in ("q", "k", "v", "proj")]
    if isinstance(module, _SpikeConvBN):
        return [(module[0].conv, module, "1")]
    return []


@torch.no_grad()
def fold_conv_bn(conv: nn.Module, bn: nn.modules.batchnorm._BatchNorm) -> None:
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    shape = (-1,) + (1,) * (conv.weight.dim() - 1)
    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
    conv.weight.mul_(scale.view(shape))
    new_bias = (bias - bn.running_mean) * scale + bn.bias
    if conv.bias is None:
        conv.bias = nn.Parameter(new_bias.clone())
    else:
        conv.bias.copy_(new_bias)


def fold_batchnorm(model: STATrack) -> STATrack:
    """A copy of `model` (eval mode) with every BatchNorm folded into its conv and removed."""
    folded = copy.deepcopy(model).eval()
    for module in list(folded.modules()):
        for conv, owner, attr in _pairs(module):
            bn = owner._modules[attr]
            if isinstance(bn, nn.Identity):
                continue
            fold_conv_bn(conv, bn)
            owner._modules[attr] = nn.Identity()
    remaining = [n for n, m in folded.named_modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    if remaining:
        raise RuntimeError(f"BatchNorm layers left unfolded: {remaining[:3]}")
    return folded


def prepare_fast(model: STATrack, channels_last: bool = True) -> STATrack:
    """Folded BN and channels-last weights: the fp32 fast path."""
    fast = fold_batchnorm(model)
    if channels_last:
        fast = fast.to(memory_format=torch.channels_last)
    return fast
