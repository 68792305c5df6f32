"""The `statrack` CLI as a user runs it: a separate process, JSON on stdout, clear errors."""

import json
import subprocess
import sys

import av
import pytest
import torch

from tracker.checkpoint import save_checkpoint
from tracker.factory import create_tracker
from tracker.model import build_model


def statrack(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_energy_json_has_the_documented_keys():
    proc = statrack("energy", "--model", "statrack_tiny", "--random", "2", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    for key in ("model", "params", "macs", "energy_mj", "ann_energy_mj", "layers"):
        assert key in data
    assert data["model"] == "statrack_tiny" and data["frames"] == 2
    assert data["layers"][0]["name"] == "backbone.downsample1_1.conv"
    assert data["ann_energy_mj"] > data["energy_mj"] > 0


def test_energy_on_a_frame_folder_with_groundtruth(tmp_path):
    import cv2
    import numpy as np

    rng = np.random.default_rng(0)
    (tmp_path / "img").mkdir()
    for i in range(1, 4):
        cv2.imwrite(str(tmp_path / "img" / f"{i:08d}.jpg"), rng.integers(0, 255, (90, 120, 3), dtype=np.uint8))
    (tmp_path / "groundtruth_rect.txt").write_text("0,0,0,0\n30,20,25,25\n31,20,25,25\n")
    proc = statrack("energy", "--model", "statrack_tiny", "--frames", str(tmp_path), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["frames"] == 2  # first frame initialises, the rest are measured


def test_bench_tracker_json_reports_both_modes():
    proc = statrack("bench", "tracker", "--models", "statrack_tiny", "--frames", "3", "--warmup", "1",
                    "--modes", "all", "--paths", "fast-fp32,fast-bf16,int8", "--json")
    assert proc.returncode == 0, proc.stderr
    entry = json.loads(proc.stdout)["models"]["statrack_tiny"]
    for mode in ("integer", "spikes"):
        assert entry[mode]["fps"] > 0 and entry[mode]["p99_ms"] >= entry[mode]["median_ms"]
        assert entry[mode]["frames_timed"] == 3
    assert entry["max_abs_diff_integer_vs_spikes"] <= 1e-4
    for path in ("fast-fp32", "fast-bf16"):
        figures = entry["paths"][path]
        assert figures["fps"] > 0 and 0.0 <= figures["mean_iou_vs_reference"] <= 1.0
    # random weights are put on the int8 grid, so the int8 path runs and equals the reference
    assert entry["paths"]["int8"]["max_score_diff_vs_reference"] == 0.0
    assert entry["paths"]["int8"]["min_iou_vs_reference"] == 1.0
    assert entry["best"]["mean_iou_vs_reference"] >= 0.99


def test_demo_writes_report_and_video(tmp_path):
    proc = statrack("demo", "--model", "statrack_tiny", "--frames", "6", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert set(report["trackers"]) == {"statrack_tiny", "opencv-mil"}
    assert len(report["trackers"]["statrack_tiny"]["frames"]) == 5
    assert (tmp_path / "overlay.mp4").stat().st_size > 1000
    assert report["note"]  # random weights: the report says so
    with av.open(str(tmp_path / "overlay.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
        assert sum(1 for _ in container.decode(stream)) == 6


def test_demo_runs_the_shipped_model_by_default(tmp_path):
    from companion.cli import build_parser

    assert build_parser().parse_args(["demo"]).model is None  # resolved to `demo` when it runs
    proc = statrack("demo", "--frames", "3", "--baseline", "none", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    (name, entry), = report["trackers"].items()
    assert entry["weights"] == "checkpoint" and report["note"] == ""
    assert name == create_tracker("demo").name


def test_bad_checkpoint_is_a_clear_error_not_a_traceback(tmp_path):
    bogus = tmp_path / "bogus.pt"
    bogus.write_bytes(b"\x00garbage")
    proc = statrack("energy", "--checkpoint", str(bogus), "--random", "1")
    assert proc.returncode == 2
    assert "not a readable checkpoint" in proc.stderr and "Traceback" not in proc.stderr


def test_checkpoint_is_usable_by_name_of_file(tmp_path):
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "tiny.pt", build_model("statrack_tiny"))
    proc = statrack("energy", "--model", str(path), "--random", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["model"] == "statrack_tiny"


@pytest.mark.parametrize("args", [["--help"], ["energy", "--help"], ["bench", "tracker", "--help"], ["demo", "--help"]])
def test_help_text(args):
    proc = statrack(*args)
    assert proc.returncode == 0 and "usage: statrack" in proc.stdout


@pytest.mark.parametrize("args,message", [
    (["bench", "tracker", "--models", "nosuch"], "unknown model: nosuch"),
    (["bench", "tracker", "--paths", "int8,turbo"], "unknown path: turbo"),
    (["bench", "tracker", "--modes", "binary"], "unknown mode: binary"),
    (["bench", "tracker", "--models", "statrack_tiny", "--frames", "0"], "--frames must be >= 1"),
    (["energy", "--model", "opencv-mil"], "not a spiking model"),
    (["energy", "--model", "statrack_tiny", "--frames", "/nonexistent/folder"], "frame folder not found"),
    (["fly", "--sim", "--threads", "0"], "--threads must be at least 1"),
    (["fly", "--sim", "--filter", "box_gate=5"], "expected KEY=VALUE with KEY one of"),
    (["fly", "--sim", "--filter", "box_gate_mahalanobis=0"], "must be positive"),
    (["fly", "--sim", "--safety", "low_battery=20"], "expected KEY=VALUE with KEY one of"),
    (["fly", "--sim", "--safety", "low_battery_action=hover"], "low_battery_action must be return or land"),
    (["fly", "--sim", "--safety", "max_speed=fast"], "safety setting max_speed='fast'"),
    (["fly", "--sim", "--report", "/dev/null/runs/report.json"], "the report cannot be written to /dev/null/runs"),
    (["fly", "--sim", "--record", "/dev/null/flight.mcap"], "the recording cannot be written to /dev/null: it is a file"),
])
def test_user_errors_are_one_clear_line(args, message):
    proc = statrack(*args)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and "Traceback" not in proc.stderr


def test_energy_box_outside_the_frame_is_a_clear_error(tmp_path):
    import cv2
    import numpy as np

    (tmp_path / "img").mkdir()
    for i in range(1, 3):
        cv2.imwrite(str(tmp_path / "img" / f"{i:08d}.jpg"), np.zeros((40, 50, 3), np.uint8))
    proc = statrack("energy", "--model", "statrack_tiny", "--frames", str(tmp_path), "--box", "500,500,5,5")
    assert proc.returncode == 2 and "outside" in proc.stderr and "Traceback" not in proc.stderr


def test_model_config_yaml_is_accepted_as_a_model(tmp_path):
    cfg = tmp_path / "m.yaml"
    cfg.write_text("base: statrack_tiny\nhead_channels: [32, 16, 16, 8]\n")
    proc = statrack("energy", "--model", str(cfg), "--random", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["model"] == "statrack_tiny"
