"""The fast inference path: BatchNorm folding is exact math; the runtime paths agree."""

import numpy as np
import pytest
import torch
from torch import nn

from tests.conftest import randomize_batchnorm, textured_frame
from tests.test_runtime import steered_model
from tracker.fast import fold_batchnorm, prepare_fast
from tracker.model import build_model
from tracker.runtime import RuntimeConfig, SpikingTracker, describe_runtime


@pytest.mark.parametrize("name", ["statrack_tiny", "statrack_s"])
def test_folding_batchnorm_is_exact_in_fp64(name):
    torch.manual_seed(0)
    model = randomize_batchnorm(build_model(name).eval()).double()
    folded = fold_batchnorm(model)
    assert not any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in folded.modules())
    assert any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in model.modules()), "the original is untouched"
    t = model.config.template_size
    gen = torch.Generator().manual_seed(1)
    z0, z1, x = (torch.randn(1, 3, s, s, generator=gen, dtype=torch.float64) for s in (t, t, 2 * t))
    with torch.inference_mode():
        for unfold in (False, True):
            a = model.set_spike_mode(unfold)(z0, z1, x)
            b = folded.set_spike_mode(unfold)(z0, z1, x)
            for key in ("score", "size", "offset"):
                assert float((getattr(a, key) - getattr(b, key)).abs().max()) < 1e-9


def test_channels_last_fast_model_matches_in_fp64():
    torch.manual_seed(0)
    model = randomize_batchnorm(build_model("statrack_tiny").eval()).double()
    fast = prepare_fast(model)
    assert fast.backbone.downsample1_1.conv.weight.is_contiguous(memory_format=torch.channels_last)
    gen = torch.Generator().manual_seed(2)
    z0, z1, x = (torch.randn(2, 3, s, s, generator=gen, dtype=torch.float64) for s in (64, 64, 128))
    with torch.inference_mode():
        assert torch.allclose(model(z0, z1, x).score, fast(z0, z1, x).score, atol=1e-9)


@pytest.mark.parametrize("path,tolerance", [("fast-fp32", 1e-3), ("fast-bf16", 1.0)])
def test_runtime_paths_map_boxes_back_like_the_reference(rng, path, tolerance):
    frame = textured_frame(rng, 240, 320)
    boxes = {}
    for p in ("reference", path):
        tracker = SpikingTracker(steered_model(offset_cells=0.5), RuntimeConfig(path=p))
        tracker.init(frame, (100, 80, 40, 40))
        boxes[p] = [tracker.update(frame).box for _ in range(3)]
    assert np.allclose(boxes["reference"], boxes[path], atol=tolerance)
    assert np.allclose(boxes["reference"][0], (110, 80, 40, 40), atol=1e-3)


def test_unknown_path_is_rejected():
    with pytest.raises(ValueError, match="fast-bf16"):
        RuntimeConfig(path="turbo")


def test_compiled_path_gives_the_fast_path_maps_bit_for_bit():
    """torch.compile fuses the elementwise work only: its maps equal the eager folded model's."""
    torch.manual_seed(0)
    model = randomize_batchnorm(build_model("statrack_tiny").eval())
    eager = SpikingTracker(model, RuntimeConfig(path="fast-fp32"))
    compiled = SpikingTracker(model, RuntimeConfig(path="compiled-fp32"))
    gen = torch.Generator().manual_seed(3)
    with torch.inference_mode():
        for _ in range(2):
            z0, z1, x = (torch.randn(1, 3, s, s, generator=gen) for s in (64, 64, 128))
            a, b = eager.network(z0, z1, x), compiled.network(z0, z1, x)
            for key in ("score", "size", "offset"):
                assert torch.equal(getattr(a, key), getattr(b, key)), key
    assert "torch.compile" in describe_runtime(compiled.config)
