"""The int8 path on grid weights is bit for bit the fp32 reference, and refuses float weights."""

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from tracker.base import iou
from tracker.bench import BenchSettings, bench_tracker, excite_batchnorm, moving_frames, time_tracker
from tracker.grid import GridError, grid_codes, is_on_grid, snap_to_grid_, spike_fed_convs
from tracker.int8 import Int8Conv, Int8ConvBnCounts, Int8CountConv, int8_available, prepare_int8, spike_counts
from tracker.model import build_model
from tracker.runtime import RuntimeConfig, SpikingTracker, describe_runtime, fastest_exact_runtime

pytestmark = pytest.mark.skipif(not int8_available(), reason="this torch has no oneDNN int8 convolution")


def grid_model(name: str = "statrack_tiny", seed: int = 1):
    torch.manual_seed(0)
    model = excite_batchnorm(build_model(name), seed=seed).eval()
    return snap_to_grid_(model, model.config.spike_levels)


def crops(model, seed: int, batch: int = 1):
    gen = torch.Generator().manual_seed(seed)
    t = model.config.template_size
    return [torch.randn(batch, 3, s, s, generator=gen) for s in (t, t, 2 * t)]


def test_snapping_puts_every_spike_fed_conv_on_the_grid_and_is_idempotent():
    torch.manual_seed(0)
    model = build_model("statrack_tiny").eval()
    assert not is_on_grid(model, 4)
    snapped = snap_to_grid_(copy.deepcopy(model), 4)
    assert is_on_grid(snapped, 4)
    again = snap_to_grid_(copy.deepcopy(snapped), 4)
    for a, b in zip(snapped.state_dict().values(), again.state_dict().values()):
        assert torch.equal(a, b)
    name, conv = spike_fed_convs(snapped)[0]
    codes, step, _ = grid_codes(conv, 4)
    assert codes.dtype == torch.int8 and int(codes.abs().max()) <= 127
    assert torch.equal(torch.log2(step), torch.round(torch.log2(step))), "steps are powers of two"
    # the stem (RGB input) is not spike-fed and stays as it was
    assert torch.equal(snapped.backbone.downsample1_1.conv.weight, model.backbone.downsample1_1.conv.weight)


def test_a_sum_beyond_fp32_exact_range_is_refused():
    conv = torch.nn.Conv2d(16384, 1, 3, bias=False)  # 4 * 127 * 147456 units > 2^24
    with torch.no_grad():
        conv.weight.fill_(1.0)
    with pytest.raises(GridError, match="2\\^24"):
        grid_codes(conv, 4)


def test_spike_counts_round_half_up_like_the_neuron():
    x = torch.tensor([-1.0, -0.0, 0.49999997, 0.5, 1.5, 2.5, 3.5, 3.9999998, 4.5, 9.0, float("inf"),
                      -float("inf")]).view(1, 1, -1, 1)
    expected = torch.floor(x.clamp(0, 4) + 0.5)
    counts = spike_counts(x, 4)
    assert counts.dtype == torch.uint8
    assert torch.equal(counts.float(), expected)
    # 0.49999997 + 0.5 rounds to 1.0 in fp32, in the reference neuron as here
    assert counts.flatten().tolist() == [0, 0, 1, 1, 2, 3, 4, 4, 4, 4, 4, 0]


def test_batch_norm_gives_the_same_bits_in_channels_last_memory():
    # the int8 path keeps BatchNorm unfolded and runs it on channels-last maps
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(1, 96, 17, 23, generator=gen) * 3
    stats = [torch.randn(96, generator=gen), torch.rand(96, generator=gen) + 0.1,
             torch.randn(96, generator=gen), torch.randn(96, generator=gen)]
    mean, var, weight, bias = stats
    ref = F.batch_norm(x, mean, var, weight, bias, False, 0.0, 1e-5)
    cl = F.batch_norm(x.contiguous(memory_format=torch.channels_last), mean, var, weight, bias, False, 0.0, 1e-5)
    one_d = F.batch_norm(x.flatten(2), mean, var, weight, bias, False, 0.0, 1e-5)
    assert torch.equal(ref, cl) and torch.equal(ref.flatten(2), one_d)


def test_one_int8_conv_equals_the_fp32_conv_exactly():
    gen = torch.Generator().manual_seed(4)
    conv = torch.nn.Conv2d(24, 48, 3, padding=1, stride=2, bias=True)
    conv.spike_input = True
    holder = torch.nn.Sequential(conv)
    snap_to_grid_(holder, 4)
    counts = torch.randint(0, 5, (1, 24, 20, 30), generator=gen)
    ref = F.conv2d(counts.float() / 4, conv.weight, conv.bias, stride=2, padding=1)
    fast = Int8Conv(conv, 4, [1, 24, 20, 30])
    out = fast(counts.to(torch.uint8).contiguous(memory_format=torch.channels_last))
    assert torch.equal(out, ref)


@pytest.mark.parametrize("name", ["statrack_tiny", "statrack_s"])
def test_int8_model_maps_are_bit_for_bit_the_reference(name):
    model = grid_model(name)
    fast = prepare_int8(model)
    assert not list(spike_fed_convs(fast)), "every spike-fed conv was replaced"
    int8_convs = [m for m in fast.modules() if isinstance(m, (Int8Conv, Int8CountConv))]
    assert sum(m.w_scale.numel() for m in int8_convs) == sum(c.out_channels for _, c in spike_fed_convs(model))
    counting = [m for m in int8_convs if isinstance(m, Int8CountConv)]
    assert len(counting) > len(int8_convs) // 3, "inner layers write spike counts directly"
    assert all(m.fused for m in fast.modules() if isinstance(m, Int8ConvBnCounts))
    with torch.inference_mode():
        for seed in (5, 6):
            a, b = model(*crops(model, seed)), fast(*crops(model, seed))
            for key in ("score", "size", "offset", "search_tokens", "template1_tokens"):
                assert torch.equal(getattr(a, key), getattr(b, key)), key
            assert 0.02 < float(b.score.std()), "the maps are not flat"


def test_negative_and_zero_batchnorm_scales_stay_exact_fused_or_not(monkeypatch):
    model = grid_model("statrack_tiny", seed=3)
    gen = torch.Generator().manual_seed(4)
    with torch.no_grad():
        for bn in (m for m in model.modules() if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d))):
            flip = torch.rand(bn.num_features, generator=gen) < 0.3
            bn.weight[flip] *= -1
            bn.weight[0] = 0.0
    fused = prepare_int8(model)
    assert all(m.fused for m in fused.modules() if isinstance(m, Int8ConvBnCounts))
    import tracker.spike_thresholds as thresholds

    monkeypatch.setattr(thresholds, "ROUNDING_SAFETY", 1e12)  # no line is safe: every layer unfused
    unfused = prepare_int8(model)
    assert not any(isinstance(m, Int8CountConv) for m in unfused.modules())
    with torch.inference_mode():
        for seed in (10, 11):
            a = model(*crops(model, seed))
            for fast in (fused, unfused):
                b = fast(*crops(model, seed))
                for key in ("score", "size", "offset"):
                    assert torch.equal(getattr(a, key), getattr(b, key)), key


def test_int8_path_is_exact_only_because_of_the_grid():
    # the same replacement on float weights (rounded only inside the int8 convs) differs
    torch.manual_seed(0)
    model = excite_batchnorm(build_model("statrack_tiny"), seed=1).eval()
    with pytest.raises(GridError, match="optim.weight_grid"):
        prepare_int8(model)
    fast = prepare_int8(model, snap=True)
    with torch.inference_mode():
        diff = (model(*crops(model, 7)).score - fast(*crops(model, 7)).score).abs().max()
    assert float(diff) > 1e-3


def test_tracked_boxes_on_the_int8_path_equal_the_reference():
    model = grid_model()
    frames, box = moving_frames(BenchSettings(frame_width=320, frame_height=240), 21)
    _, ref_boxes = time_tracker(bench_tracker(model, "integer"), frames, box, warmup=0)
    int8_tracker = bench_tracker(model, "integer", "int8")
    assert int8_tracker.config.path == "int8"
    _, boxes = time_tracker(int8_tracker, frames, box, warmup=0)
    ious = np.array([iou(a, b) for a, b in zip(boxes, ref_boxes)])
    assert ious.min() == 1.0
    assert len({tuple(np.round(b, 3)) for b in ref_boxes}) > 3, "the boxes move"


def test_auto_resolves_to_int8_on_the_grid_and_to_the_reference_otherwise():
    assert fastest_exact_runtime().path == "auto"
    on_grid = SpikingTracker(grid_model(), fastest_exact_runtime())
    assert on_grid.config.path == "int8" and "int8" in describe_runtime(on_grid.config)
    torch.manual_seed(0)
    off_grid = SpikingTracker(build_model("statrack_tiny"), fastest_exact_runtime())
    assert off_grid.config.path == "reference"
    in_spike_mode = SpikingTracker(grid_model(), fastest_exact_runtime(mode="spikes"))
    assert in_spike_mode.config.path == "reference", "spike mode has no int8 path"
    with pytest.raises(ValueError, match="integer mode"):
        RuntimeConfig(path="int8", mode="spikes")
    with pytest.raises(GridError):
        SpikingTracker(build_model("statrack_tiny"), RuntimeConfig(path="int8"))


def test_compiled_int8_path_keeps_the_reference_bits():
    """Under torch.compile BatchNorm and sigmoid stay ATen calls and the fused neuron passes are
    exact float ops, so the compiled int8 network still gives the reference's maps."""
    model = grid_model()
    compiled = SpikingTracker(model, RuntimeConfig(path="compiled-int8"))
    assert "torch.compile" in describe_runtime(compiled.config)
    with torch.inference_mode():
        for seed in (8, 9):
            a, b = model(*crops(model, seed)), compiled.network(*crops(model, seed))
            for key in ("score", "size", "offset"):
                assert torch.equal(getattr(a, key), getattr(b, key)), key


def test_the_shipped_demo_model_is_on_the_grid_and_flies_the_int8_path():
    from tracker.checkpoint import load_checkpoint
    from tracker.factory import default_checkpoint

    path = default_checkpoint()
    assert path is not None, "the demo checkpoint ships with the package"
    model, meta = load_checkpoint(path)
    assert is_on_grid(model, model.config.spike_levels) and meta["weight_grid"] is True
    tracker = SpikingTracker(model, fastest_exact_runtime())
    assert tracker.config.path == "int8"
    with torch.inference_mode():
        a, b = model(*crops(model, 10)), tracker.network(*crops(model, 10))
    assert torch.equal(a.score, b.score) and torch.equal(a.size, b.size) and torch.equal(a.offset, b.offset)


def test_the_benchmark_skips_the_int8_path_of_a_float_checkpoint(tmp_path):
    from tracker.bench import run_benchmark
    from tracker.checkpoint import save_checkpoint

    torch.manual_seed(0)
    save_checkpoint(tmp_path / "float.pt", excite_batchnorm(build_model("statrack_tiny"), seed=1))
    report = run_benchmark([], BenchSettings(frames=2, warmup=1, frame_width=320, frame_height=240),
                           ("integer",), str(tmp_path / "float.pt"), progress=False, fast_paths=("int8",))
    entry = report["models"]["statrack_tiny"]
    assert "optim.weight_grid" in entry["paths"]["int8"]["skipped"]
    assert entry["best"]["path"] == "reference"


def test_export_grid_writes_a_checkpoint_the_int8_path_runs(tmp_path, capsys):
    from companion.cli import main
    from tracker.checkpoint import load_checkpoint

    out = tmp_path / "grid.pt"
    assert main(["export", "--model", "statrack_tiny", "--grid", str(out)]) == 0
    assert "spike-fed convs on the int8 grid" in capsys.readouterr().out
    model, meta = load_checkpoint(out)
    assert is_on_grid(model, 4) and meta["weight_grid"] is True
    assert SpikingTracker(model, fastest_exact_runtime()).config.path == "int8"
    assert main(["export", "--model", "statrack_tiny"]) != 0, "neither --onnx nor --grid"
