"""Energy estimate: MAC counts against the analytic per-layer counts at the 256x384 RPM canvas
(the 10M stem's 86,704,128 is also the figure of SDTrack's energy script), and the paper's formula."""

import pytest
import torch

from tests.conftest import randomize_batchnorm
from tracker.energy import E_AC_PJ, E_MAC_PJ, EnergyMeter, random_inputs
from tracker.model import build_model


def _measure(name, model=None, frames=1, mode=False):
    model = model or build_model(name).eval()
    model.set_spike_mode(mode)
    gen = torch.Generator().manual_seed(0)
    with torch.inference_mode(), EnergyMeter(model) as meter:
        for _ in range(frames):
            model(*random_inputs(model, 1, gen))
    return meter.report()


@pytest.mark.parametrize("name,stem,backbone,head,head_conv1", [
    ("statrack", 86_704_128, 7.838e9, 0.722e9, 424.7e6),
    ("statrack_s", 57_802_752, 3.745e9, 0.637e9, 339.7e6),
])
def test_mac_counts_match_the_analytic_counts(name, stem, backbone, head, head_conv1):
    report = _measure(name)
    layers = {layer.name: layer for layer in report.layers}
    assert layers["backbone.downsample1_1.conv"].macs == stem
    assert layers["backbone.downsample1_1.conv"].kind == "mac"
    total = lambda prefix: sum(l.macs for l in report.layers if l.name.startswith(prefix))  # noqa: E741,E731
    assert abs(total("backbone") - backbone) / backbone < 1e-3
    assert abs(total("head") - head) / head < 1e-3
    conv1 = sum(layers[f"head.{b}_branch.0.0.conv"].macs for b in ("score", "offset", "size"))
    assert abs(conv1 - head_conv1) / head_conv1 < 1e-3
    assert report.frames == 1 and report.params == build_model(name).num_parameters()


def test_block3_attention_and_projection_macs():
    layers = {layer.name: layer for layer in _measure("statrack").layers}
    qkv = sum(layers[f"backbone.block3.0.attn.{k}_conv"].macs for k in "qkv")
    assert abs(qkv - 84.93e6) / 84.93e6 < 1e-3
    products = layers["backbone.block3.0.attn.kv"].macs + layers["backbone.block3.0.attn.qkv"].macs
    assert abs(products - 14.2e6) / 14.2e6 < 5e-3
    assert abs(layers["backbone.downsample4.conv.conv"].macs - 159.25e6) / 159.25e6 < 1e-3


def test_energy_follows_the_paper_formula_with_measured_rates():
    model = randomize_batchnorm(build_model("statrack_tiny").eval())
    report = _measure("statrack_tiny", model, frames=2)
    assert 0.05 < report.mean_firing_rate < 1.0
    expected = 0.0
    for layer in report.layers:
        if layer.kind == "mac":
            assert layer.firing_rate == 1.0
            expected += layer.macs * E_MAC_PJ
        else:
            expected += 4 * layer.firing_rate * layer.macs * E_AC_PJ
    assert report.energy_mj == pytest.approx(expected * 1e-9)
    assert report.ann_energy_mj == pytest.approx(report.macs * E_MAC_PJ * 1e-9)
    assert report.energy_mj < report.ann_energy_mj
    assert report.frames == 2


def test_spike_mode_measures_the_same_rates_and_macs():
    model = randomize_batchnorm(build_model("statrack_tiny").eval())
    integer = _measure("statrack_tiny", model)
    spikes = _measure("statrack_tiny", model, mode=True)
    assert [l.macs for l in integer.layers] == [l.macs for l in spikes.layers]  # noqa: E741
    assert spikes.energy_mj == pytest.approx(integer.energy_mj, rel=1e-5)
