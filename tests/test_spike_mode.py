"""Spike-driven inference is real: unfolding into T binary steps gives the integer-mode maps,
and in spike mode every conv/linear input except the stem's and the head's last 1x1 is 0/1.

Note on fp32: a pre-activation that lands within float rounding of a half-integer can round
to a different count in the two modes (different summation order), and such a flip can
cascade. The fp64 test shows the equality is structural; the fp32 test is the issue's
figure on fixed seeds.
"""

import pytest
import torch
from torch import nn

from tests.conftest import randomize_batchnorm
from tracker.model import build_model
from tracker.spiking import FiringRateProbe


def _maps_both_modes(name: str, dtype: torch.dtype, seed: int = 0):
    torch.manual_seed(seed)
    model = randomize_batchnorm(build_model(name).eval()).to(dtype)
    t = model.config.template_size
    gen = torch.Generator().manual_seed(seed)
    z0, z1, x = (torch.randn(1, 3, s, s, generator=gen, dtype=dtype) for s in (t, t, 2 * t))
    with torch.inference_mode():
        with FiringRateProbe(model) as probe:
            integer = model.set_spike_mode(False)(z0, z1, x)
        spikes = model.set_spike_mode(True)(z0, z1, x)
    rates = list(probe.rates().values())
    diff = max(float((getattr(integer, k) - getattr(spikes, k)).abs().max()) for k in ("score", "size", "offset"))
    return diff, sum(rates) / len(rates), integer


@pytest.mark.parametrize("name", ["statrack", "statrack_s"])
def test_integer_and_spike_modes_agree_in_fp32(name):
    diff, mean_rate, out = _maps_both_modes(name, torch.float32)
    assert mean_rate > 0.1, "the network must really fire for the comparison to mean anything"
    assert float(out.offset.abs().max()) > 0.01
    assert diff <= 1e-4


@pytest.mark.parametrize("name", ["statrack", "statrack_s"])
def test_integer_and_spike_modes_agree_in_fp64(name):
    diff, mean_rate, _ = _maps_both_modes(name, torch.float64, seed=3)
    assert mean_rate > 0.1
    assert diff <= 1e-9


def _layer_inputs(model: nn.Module, inputs) -> dict[str, torch.Tensor]:
    seen: dict[str, torch.Tensor] = {}
    handles = []
    for name, module in model.named_modules():
        if isinstance(module, (nn.Conv1d, nn.Conv2d, nn.Linear)):
            handles.append(module.register_forward_pre_hook(
                lambda m, args, name=name: seen.__setitem__(name, args[0].detach().clone())))
    with torch.inference_mode():
        model(*inputs)
    for h in handles:
        h.remove()
    return seen


@pytest.mark.parametrize("name", ["statrack_s", "statrack_tiny"])
def test_spike_mode_feeds_only_binary_tensors_after_the_stem(name):
    model = randomize_batchnorm(build_model(name).eval())
    t = model.config.template_size
    gen = torch.Generator().manual_seed(0)
    inputs = tuple(torch.randn(1, 3, s, s, generator=gen) for s in (t, t, 2 * t))
    real_input_layers = {"backbone.downsample1_1.conv", "head.score_branch.4", "head.offset_branch.4",
                         "head.size_branch.4"}
    spike_inputs = _layer_inputs(model.set_spike_mode(True), inputs)
    integer_inputs = _layer_inputs(model.set_spike_mode(False), inputs)
    assert set(spike_inputs) == set(integer_inputs) and len(spike_inputs) > 100
    non_binary_in_integer_mode = 0
    for layer, tensor in spike_inputs.items():
        values = set(tensor.unique().tolist())
        if layer in real_input_layers:
            assert not values <= {0.0, 1.0}, f"{layer} should see real values"
            continue
        assert values <= {0.0, 1.0}, f"{layer} saw non-binary input {sorted(values)[:6]} in spike mode"
        non_binary_in_integer_mode += not set(integer_inputs[layer].unique().tolist()) <= {0.0, 1.0}
    # In integer mode the same layers see multi-level counts (k/4): the check above can fail.
    assert non_binary_in_integer_mode > 50
