"""ONNX export of the integer-mode network and the onnxruntime backend of the tracker."""

import numpy as np
import onnx
import pytest
import torch

from companion.cli import main
from tracker.base import iou
from tracker.bench import BenchSettings, excite_batchnorm, moving_frames
from tracker.factory import create_tracker
from tracker.model import build_model
from tracker.onnx_backend import OnnxError, OnnxNetwork, export_onnx
from tracker.runtime import RuntimeConfig, SpikingTracker


@pytest.fixture(scope="module")
def firing_model():
    torch.manual_seed(3)
    return excite_batchnorm(build_model("statrack_tiny"), seed=4)


@pytest.fixture(scope="module")
def exported(firing_model, tmp_path_factory):
    path = tmp_path_factory.mktemp("onnx") / "tiny.onnx"
    return export_onnx(firing_model, path, name="tiny-test")


def test_onnxruntime_matches_torch(exported, firing_model):
    assert exported["max_abs_diff"] <= 1e-3
    net = OnnxNetwork(exported["path"])
    assert net.config == firing_model.config and net.name == "tiny-test"
    gen = torch.Generator().manual_seed(9)
    t, s = firing_model.config.template_size, firing_model.config.search_size
    z0, z1, x = torch.randn(1, 3, t, t, generator=gen), torch.randn(1, 3, t, t, generator=gen), \
        torch.randn(1, 3, s, s, generator=gen)
    with torch.inference_mode():
        ref = firing_model.eval()(z0, z1, x)
    got = net(z0, z1, x)
    for name in ("score", "size", "offset"):
        assert torch.allclose(getattr(got, name), getattr(ref, name), atol=1e-3)
    assert float(ref.score.std()) > 0  # the maps carry information, not a constant


def test_tracker_on_onnx_file_follows_the_torch_tracker(exported, firing_model):
    frames, box = moving_frames(BenchSettings(frame_width=320, frame_height=240), 25)
    reference = SpikingTracker(firing_model, RuntimeConfig())
    onnx_tracker = create_tracker(exported["path"])
    assert onnx_tracker.config.backend == "onnxruntime"
    reference.init(frames[0], box)
    onnx_tracker.init(frames[0], box)
    ious = [iou(reference.update(f).box, onnx_tracker.update(f).box) for f in frames[1:]]
    assert np.mean(ious) >= 0.99 and min(ious) >= 0.9


def test_backend_option_exports_through_the_cache(firing_model, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    tracker = SpikingTracker(firing_model, RuntimeConfig(backend="onnxruntime"))
    files = list((tmp_path / "statrack" / "onnx").glob("*.onnx"))
    assert len(files) == 1 and isinstance(tracker.model, OnnxNetwork)
    SpikingTracker(firing_model, RuntimeConfig(backend="onnxruntime"))  # second time: from the cache
    assert list((tmp_path / "statrack" / "onnx").glob("*.onnx")) == files


def test_bad_inputs_are_refused(exported, tmp_path):
    with pytest.raises(ValueError, match="integer-mode"):
        RuntimeConfig(backend="onnxruntime", mode="spikes")
    with pytest.raises(ValueError, match="path reference"):
        RuntimeConfig(backend="onnxruntime", path="fast-bf16")
    with pytest.raises(OnnxError, match="integer mode only"):
        OnnxNetwork(exported["path"]).set_spike_mode(True)
    with pytest.raises(OnnxError, match="not found"):
        OnnxNetwork(tmp_path / "missing.onnx")
    foreign = onnx.load(exported["path"])
    del foreign.metadata_props[:]
    onnx.save(foreign, str(tmp_path / "foreign.onnx"))
    with pytest.raises(OnnxError, match="not a statrack export"):
        OnnxNetwork(tmp_path / "foreign.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(OnnxError, match="cannot load"):
        OnnxNetwork(tmp_path / "junk.onnx")


def test_export_cli(tmp_path, capsys):
    out = tmp_path / "m.onnx"
    assert main(["export", "--model", "statrack_tiny", "--onnx", str(out)]) == 0
    assert "max |diff|" in capsys.readouterr().out and out.stat().st_size > 100_000


def test_companion_default_is_the_fastest_exact_path():
    from tracker.runtime import describe_runtime, fastest_exact_runtime

    default = fastest_exact_runtime()
    # auto: int8 on a grid checkpoint, the reference otherwise (tests/test_int8_path.py resolves it)
    assert default.backend == "torch" and default.path == "auto" and default.mode == "integer"
    assert "int8" in describe_runtime(default) and "fp32" in describe_runtime(default)
    assert "onnxruntime" in describe_runtime(RuntimeConfig(backend="onnxruntime"))
    assert "bf16" in describe_runtime(RuntimeConfig(path="fast-bf16"))
