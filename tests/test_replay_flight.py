"""Record a short simulated flight with a spiking tracker, then replay it in every mode.

The flight runs as a real `statrack fly --sim` process (simulator, camera bridge, MAVLink);
the replays run here on the file it wrote.
"""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from companion.recording_reader import read_recording
from companion.replay import RECORDED, TRUTH, replay
from companion.tlog import read_tlog
from companion.topics import MEASUREMENT, TICK
from tracker.bench import excite_batchnorm
from tracker.checkpoint import save_checkpoint
from tracker.factory import create_tracker
from tracker.model import build_model
from tracker.runtime import RuntimeConfig

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    root = tmp_path_factory.mktemp("flight")
    torch.manual_seed(5)
    model = build_model("statrack_tiny")
    excite_batchnorm(model)  # untrained weights that still fire, so boxes move
    checkpoint = save_checkpoint(root / "tiny.pt", model, {"name": "statrack_tiny"})
    out = {name: root / name for name in ("rec.mcap", "link.tlog", "overlay.mp4", "flight.png", "report.json")}
    cmd = [sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "fly", "--sim", "--sim-boot-time", "2",
           "--seconds", "6", "--height", "8", "--distance", "8", "--tracker", str(checkpoint),
           "--record", str(out["rec.mcap"]), "--record-format", "png", "--tlog", str(out["link.tlog"]),
           "--video", str(out["overlay.mp4"]), "--plot", str(out["flight.png"]), "--report", str(out["report.json"])]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "recording:" in proc.stdout and "video:" in proc.stdout and "plot:" in proc.stdout
    out["checkpoint"] = checkpoint
    out["fly_report"] = json.loads(out["report.json"].read_text())
    out["recording"] = read_recording(out["rec.mcap"])
    return out


def test_recording_holds_the_flight(flight):
    rec, report = flight["recording"], flight["fly_report"]
    assert rec.complete
    assert rec.config["tracker"]["name"] == "statrack_tiny"
    assert len(rec.of(MEASUREMENT)) == report["frames"] + 1  # + the initialisation frame
    assert len(rec.images) == report["frames"] + 1
    assert len(rec.truth) == len(rec.images)
    assert len(rec.of(TICK)) >= 0.9 * report["setpoints_sent"]
    kinds = {m["direction"] for m in rec.mavlink}
    assert kinds == {"in", "out"}
    assert report["recording"]["images_dropped"] == 0


def test_recorded_outputs_reproduce_the_setpoints_exactly(flight):
    result = replay(flight["recording"], RECORDED, progress=False)
    r = result.report
    assert r["ticks"] > 60 and r["setpoints_compared"] > 60
    assert r["setpoint_max_abs_diff"] == 0.0 and r["setpoint_sent_mismatches"] == 0 and r["commands_differ"] == 0
    assert r["exact"]
    # the flight and its replay score with one observer, fed the same frames and ticks in order
    for key in ("tracker_iou_mean", "in_view_fraction", "distance_error_m", "height_error_m"):
        assert r[key] == flight["fly_report"][key], key


def test_rerunning_the_same_checkpoint_reproduces_within_float_tolerance(flight):
    # the settings the flight ran with (fly's default post-processing: one pass, no mirror average)
    flown = flight["recording"].config["tracker"]["runtime"]
    assert flown["flip_average"] is False and flown["lost_score"] == 0.4
    tracker = create_tracker(str(flight["checkpoint"]), None, RuntimeConfig(**flown))
    r = replay(flight["recording"], tracker, progress=False).report
    assert r["frames_without_image"] == 0
    assert r["setpoint_sent_mismatches"] == 0
    assert r["setpoint_max_abs_diff"] < 1e-4
    assert r["tracker_iou_mean"] == pytest.approx(r["recorded_tracker_iou_mean"], abs=1e-4)


def test_another_tracker_shows_the_difference(flight):
    recorded = replay(flight["recording"], RECORDED, progress=False).report
    truth = replay(flight["recording"], TRUTH, progress=False).report
    assert truth["tracker_iou_mean"] == 1.0
    assert recorded["tracker_iou_mean"] < 0.9  # the untrained tracker is not the truth
    assert truth["setpoint_max_abs_diff"] > 1e-3
    mil = replay(flight["recording"], create_tracker("opencv-mil"), progress=False).report
    assert mil["tracker"] == "opencv-mil"
    assert mil["tracker_iou_mean"] != pytest.approx(recorded["tracker_iou_mean"], abs=1e-3)
    assert mil["setpoint_max_abs_diff"] > 1e-3


def test_video_and_plot_are_written_and_not_trivial(flight):
    cap = cv2.VideoCapture(str(flight["overlay.mp4"]))
    frames = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(image)
    cap.release()
    assert len(frames) >= 0.9 * len(flight["recording"].images)
    assert frames[0].shape[:2] == (480, 640)
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1.0  # the picture changes
    plot = cv2.imread(str(flight["flight.png"]))
    assert plot is not None and plot.shape[0] > 600 and plot.shape[1] > 800 and plot.std() > 10


def test_truncated_recording_replays_up_to_its_last_complete_chunk(flight, tmp_path):
    data = flight["rec.mcap"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rec = read_recording(cut)
    assert rec.truncated is not None
    r = replay(rec, RECORDED, progress=False).report
    assert 0 < r["frames"] < len(flight["recording"].of(MEASUREMENT))
    assert r["exact"] and not r["complete"]


def test_tlog_of_the_link_has_the_telemetry(flight):
    tlog = read_tlog(flight["link.tlog"])
    assert int(tlog["messages"]) > 200
    assert tlog["alt"].max() > 6.0  # the take-off to 8 m is in it
    assert len(tlog["mode_t"]) >= 2  # at least boot mode and the follow mode


def test_replay_cli_writes_report_video_and_plot(flight, tmp_path):
    report = tmp_path / "replay.json"
    cmd = [sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "replay", str(flight["rec.mcap"]),
           "--tracker", "truth", "--report", str(report), "--plot", str(tmp_path / "p.png"),
           "--tlog", str(flight["link.tlog"]), "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(report.read_text())
    assert data["frames"] > 0 and data["tracker_iou_mean"] == 1.0 and "setpoint_max_abs_diff" in data
    assert (tmp_path / "p.png").stat().st_size > 20_000
