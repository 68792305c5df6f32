"""conv -> BatchNorm -> neuron fused into one count-writing int8 conv gives the reference's counts."""

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from tracker import spike_thresholds
from tracker.grid import grid_step, snap_to_grid_
from tracker.int8 import Int8ConvBnCounts, int8_available, spike_counts
from tracker.spike_thresholds import count_thresholds, fit_count_line, reference_counts
from tracker.spiking import SpikeConv, quantize_spikes

LEVELS = 4


def layer(in_ch: int, out_ch: int, kernel: int, bias: bool, dims: int = 2, seed: int = 0):
    """A grid SpikeConv and a BatchNorm with varied statistics, some scales negative, one zero."""
    torch.manual_seed(seed)
    spike_conv = SpikeConv(in_ch, out_ch, kernel, padding=kernel // 2 if dims == 2 else 0, bias=bias,
                           levels=LEVELS, dims=dims)
    with torch.no_grad():
        spike_conv.conv.weight.normal_(0, 0.3)
        if bias:
            spike_conv.conv.bias.normal_(0, 0.5)
    holder = nn.Sequential(spike_conv)
    snap_to_grid_(holder, LEVELS)
    bn = (nn.BatchNorm2d if dims == 2 else nn.BatchNorm1d)(out_ch).eval()
    with torch.no_grad():
        bn.running_mean.normal_(0, 1.0)
        bn.running_var.uniform_(0.2, 3.0)
        bn.weight.normal_(0, 1.5)
        bn.weight[0] = 0.0
        bn.weight[1] = -abs(float(bn.weight[1])) - 0.1
        bn.bias.normal_(1.0, 1.0)
    return spike_conv, bn


def every_sum(lo: int, hi: int, channels: int) -> torch.Tensor:
    return torch.arange(lo, hi + 1, dtype=torch.int64).expand(channels, -1)


@pytest.mark.parametrize("bias", [False, True])
def test_thresholds_describe_the_reference_count_at_every_possible_sum(bias):
    spike_conv, bn = layer(3, 12, 3, bias)
    codes, sign, t, lo, hi = count_thresholds(spike_conv.conv, bn, LEVELS)
    a = every_sum(int(lo.min()), int(hi.max()), 12)
    inside = (a >= lo[:, None]) & (a <= hi[:, None])
    unit = grid_step(spike_conv.conv.weight) / LEVELS
    bias_t = spike_conv.conv.bias.detach() if bias else None
    expected = reference_counts(a * sign[:, None], unit, bias_t, bn, LEVELS)
    from_thresholds = (a[:, :, None] >= t[:, None, :]).sum(-1)
    assert torch.equal(from_thresholds[inside], expected[inside])
    assert bool((expected[inside] > 0).any()) and bool((expected[inside] < LEVELS).any()), "a layer that fires"
    assert bool((sign < 0).any()), "negative BatchNorm scales are covered"


@pytest.mark.parametrize("bias", [False, True])
def test_the_fitted_line_reproduces_every_count_with_margin(bias):
    spike_conv, bn = layer(3, 12, 3, bias, seed=1)
    line = fit_count_line(spike_conv.conv, bn, LEVELS)
    assert line is not None and line.margin > 0
    assert bool((line.slope > 0).all())
    _, sign, t, lo, hi = count_thresholds(spike_conv.conv, bn, LEVELS)
    a = every_sum(int(lo.min()), int(hi.max()), 12)
    inside = (a >= lo[:, None]) & (a <= hi[:, None])
    v = a.double() * line.slope.double()[:, None] + line.offset.double()[:, None]
    fused = torch.round(v.clamp(0, LEVELS)).to(torch.int64)
    from_thresholds = (a[:, :, None] >= t[:, None, :]).sum(-1)
    assert torch.equal(fused[inside], from_thresholds[inside])


def reference_layer(spike_conv, bn, x):
    """The reference: neuron -> conv -> BatchNorm -> neuron, as integer counts."""
    with torch.inference_mode():
        return torch.round(quantize_spikes(bn(spike_conv(x)), LEVELS) * LEVELS)


@pytest.mark.skipif(not int8_available(), reason="this torch has no oneDNN int8 convolution")
@pytest.mark.parametrize("shape", [(16, 32, 3, True, 2), (32, 32, 7, False, 2), (24, 96, 1, True, 1)])
def test_fused_int8_conv_writes_the_reference_counts(shape):
    in_ch, out_ch, kernel, bias, dims = shape
    spike_conv, bn = layer(in_ch, out_ch, kernel, bias, dims, seed=2)
    if kernel == 7:  # depthwise, as in SepConv
        spike_conv = SpikeConv(in_ch, out_ch, 7, padding=3, groups=in_ch, levels=LEVELS)
        with torch.no_grad():
            spike_conv.conv.weight.normal_(0, 0.3)
        snap_to_grid_(nn.Sequential(spike_conv), LEVELS)
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(1, in_ch, 24, 24, generator=gen) * 2 + 1
    ref_in = x.flatten(2) if dims == 1 else x
    expected = reference_layer(spike_conv, bn, ref_in)
    fused = Int8ConvBnCounts(spike_conv.conv, bn, LEVELS, [1, in_ch, 24, 24])
    assert fused.fused
    with torch.inference_mode():
        out = fused(spike_counts(x, LEVELS))
    assert out.dtype == torch.uint8
    out = out.flatten(2) if dims == 1 else out
    assert torch.equal(out.to(torch.float32), expected)
    assert 0.05 < float((expected > 0).float().mean()) < 0.95, "the layer fires sometimes, not always"


@pytest.mark.skipif(not int8_available(), reason="this torch has no oneDNN int8 convolution")
def test_a_layer_without_a_safe_line_runs_unfused_and_stays_exact(monkeypatch):
    spike_conv, bn = layer(16, 32, 3, True, seed=4)
    monkeypatch.setattr(spike_thresholds, "ROUNDING_SAFETY", 1e12)  # no line is safe enough now
    assert fit_count_line(spike_conv.conv, bn, LEVELS) is None
    unfused = Int8ConvBnCounts(spike_conv.conv, bn, LEVELS, [1, 16, 20, 20])
    assert not unfused.fused
    x = torch.randn(1, 16, 20, 20, generator=torch.Generator().manual_seed(5)) * 2 + 1
    with torch.inference_mode():
        out = unfused(spike_counts(x, LEVELS))
    assert torch.equal(out.to(torch.float32), reference_layer(spike_conv, bn, x))


def test_reference_counts_match_the_reference_batchnorm_and_neuron():
    spike_conv, bn = layer(3, 6, 3, True, seed=6)
    unit = grid_step(spike_conv.conv.weight) / LEVELS
    acc = torch.randint(-300, 300, (6, 50), generator=torch.Generator().manual_seed(7))
    x = (acc.double() * unit.double()[:, None] + spike_conv.conv.bias.detach().double()[:, None]).float()
    with torch.inference_mode():
        y = F.batch_norm(x[None, :, :, None], bn.running_mean, bn.running_var, bn.weight, bn.bias, False, 0.0, bn.eps)
    expected = torch.round(quantize_spikes(y, LEVELS) * LEVELS)[0, :, :, 0].to(torch.int64)
    assert torch.equal(reference_counts(acc, unit, spike_conv.conv.bias.detach(), bn, LEVELS), expected)


@pytest.mark.skipif(not int8_available(), reason="this torch has no oneDNN int8 convolution")
def test_a_batchnorm_without_affine_terms_fuses_too():
    spike_conv, affine = layer(16, 24, 3, True, seed=8)
    bn = nn.BatchNorm2d(24, affine=False).eval()
    with torch.no_grad():
        bn.running_mean.copy_(affine.running_mean)
        bn.running_var.copy_(affine.running_var)
    fused = Int8ConvBnCounts(spike_conv.conv, bn, LEVELS, [1, 16, 20, 20])
    assert fused.fused
    x = torch.randn(1, 16, 20, 20, generator=torch.Generator().manual_seed(9)) * 2 + 1
    with torch.inference_mode():
        out = fused(spike_counts(x, LEVELS))
    expected = reference_layer(spike_conv, bn, x)
    assert torch.equal(out.to(torch.float32), expected)
    assert 0.05 < float((expected > 0).float().mean()) < 0.95


@pytest.mark.skipif(not int8_available(), reason="this torch has no oneDNN int8 convolution")
def test_a_channel_with_one_threshold_in_range_gets_a_steep_safe_line():
    # a tiny BatchNorm scale and a large mean leave some channels one count step inside their
    # range; a line of the reference's own slope has too little margin there, a steeper one fits
    spike_conv, bn = layer(16, 32, 3, True, seed=1)
    with torch.no_grad():
        bn.weight.mul_(1e-4 / 1.5)
        bn.running_mean.mul_(30)
    fused = Int8ConvBnCounts(spike_conv.conv, bn, LEVELS, [1, 16, 20, 20])
    assert fused.fused
    x = torch.randn(1, 16, 20, 20, generator=torch.Generator().manual_seed(0)) * 2 + 1
    with torch.inference_mode():
        out = fused(spike_counts(x, LEVELS))
    assert torch.equal(out.to(torch.float32), reference_layer(spike_conv, bn, x))


def test_the_grid_needs_a_power_of_two_neuron_range():
    from tracker.grid import GridError, grid_codes

    spike_conv, _ = layer(4, 8, 1, False)
    grid_codes(spike_conv.conv, 4)
    for levels in (3, 6, 256):
        with pytest.raises(GridError, match="power-of-two"):
            grid_codes(spike_conv.conv, levels)
