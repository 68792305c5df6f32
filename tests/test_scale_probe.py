"""The scale probe (training/scale_probe.py): its figures on a network whose size head is known,
and on the shipped demo model, whose head is known to follow the crop in part."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import textured_frame
from tests.test_runtime import steered_model
from tracker.factory import create_tracker
from tracker.runtime import RuntimeConfig, SpikingTracker
from training.datasets.benchmarks import BenchmarkSequence, synthetic_sequences
from training.scale_probe import DEFAULT_SCALES, follow_slope, probe_scales, raw_runtime, scaled_box


class _Frames:
    def __init__(self, frames):
        self.frames = frames

    def frame(self, index):
        return self.frames[index]


def _sequence(rng, boxes, name="still"):
    frames = [textured_frame(rng, 480, 640) for _ in boxes]
    return BenchmarkSequence(name, None, np.asarray(boxes, dtype=np.float64), renderer=_Frames(frames))


def test_a_head_that_copies_the_crop_follows_it_fully(rng):
    # size 0.5 of the crop (4x the search box): the box is 2x the search box whatever the target
    tracker = SpikingTracker(steered_model(size_norm=0.5), raw_runtime())
    seq = _sequence(rng, [(300, 200, 40, 40), (300, 200, 40, 40), (310, 190, 40, 40)])
    result = probe_scales(tracker, [seq], scales=(0.7, 1.0, 1.4))
    assert [r.scale for r in result.rows] == [0.7, 1.0, 1.4]
    for row in result.rows:
        assert row.samples == 2
        assert row.size_error == pytest.approx(math.log(2 * row.scale), abs=0.02)
        assert row.centre_error == pytest.approx(0.0, abs=1e-3)  # the offset puts it on the search centre
        assert row.aspect_error == pytest.approx(0.0, abs=1e-6)
    assert result.follow == pytest.approx(1.0, abs=0.03)
    assert result.skipped == 0


def test_aspect_and_frame_edge(rng):
    # a 2:1 target seen by a head that answers squares; near the edge the 1.4x box leaves the frame
    tracker = SpikingTracker(steered_model(size_norm=0.25), raw_runtime())
    seq = _sequence(rng, [(300, 200, 80, 40), (300, 200, 80, 40), (3, 200, 80, 40)])
    result = probe_scales(tracker, [seq], scales=(1.0, 1.4))
    assert result.row(1.0).aspect_error == pytest.approx(math.log(2.0), abs=1e-6)
    assert result.row(1.0).samples == 2 and result.row(1.4).samples == 1
    assert result.skipped == 1


def test_a_damped_tracker_is_refused(rng):
    seq = _sequence(rng, [(300, 200, 40, 40)] * 2)
    with pytest.raises(ValueError, match="raw_runtime"):
        probe_scales(SpikingTracker(steered_model(), RuntimeConfig()), [seq])
    with pytest.raises(ValueError, match="positive"):
        probe_scales(SpikingTracker(steered_model(), raw_runtime()), [seq], scales=(1.0, -1.0))


def test_follow_slope_and_scaled_box():
    x = np.log([0.5, 1.0, 2.0])
    assert follow_slope(x, 0.3 * x + 0.1) == pytest.approx(0.3)
    assert math.isnan(follow_slope(np.zeros(3), np.arange(3.0)))
    assert np.allclose(scaled_box(np.array([10.0, 20.0, 40.0, 20.0]), 1.5), (0.0, 15.0, 60.0, 30.0))


def test_the_shipped_model_measures_size_rather_than_following_the_crop():
    """A regression guard on the shipped model's size head and on the probe together: it measures
    the target's size, with little of the crop's scale in its answer (follow 0 is a head that
    ignores the crop, 1 one that only echoes it; v5 measured 0.16, v6 0.03 on these seeds), and
    its size error grows with the crop's scale error."""
    tracker = create_tracker("demo", None, raw_runtime())
    result = probe_scales(tracker, synthetic_sequences([7000, 7001, 7002, 7003], 6), scales=(0.7, 1.0, 1.4))
    assert abs(result.row(1.0).size_error) < 0.1
    assert result.row(1.0).iou > 0.6
    assert -0.1 < result.follow < 0.3
    assert result.row(0.7).size_error < result.row(1.0).size_error < result.row(1.4).size_error


def test_cli_writes_report_and_plot(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "probe", "--tracker", "statrack_tiny",
                           "--seeds", "7000-7001", "--frames", "3", "--scales", "1,1.4", "--out", str(tmp_path),
                           "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert [r["scale"] for r in report["rows"]] == [1.0, 1.4] and report["sequences"] == 2
    assert json.loads((tmp_path / "probe.json").read_text()) == report
    assert (tmp_path / "scale_probe.png").stat().st_size > 5000
    bad = subprocess.run([sys.executable, "-m", "companion.cli", "probe", "--tracker", "opencv-mil"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "OpenCV trackers have none" in bad.stderr


def test_cli_default_scales_are_the_probes():
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "probe", "--tracker", "statrack_tiny",
                           "--seeds", "7000", "--frames", "2", "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert tuple(r["scale"] for r in json.loads(proc.stdout)["rows"]) == DEFAULT_SCALES
