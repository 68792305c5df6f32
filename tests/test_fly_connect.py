"""`statrack fly --connect` as a SITL user runs it: the simulator is started on its own
(`statrack sim`, as PX4 or ArduPilot SITL would be) and the companion connects to it, with the
rendered world as its camera (`--source sim:URL`, the autopilot's second MAVLink port), on both
links and both personalities. And the pre-flight checks: each bad input is one line and exit
status 2, and the simulator's own log shows that nothing was asked of the vehicle."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from companion.commands.sim import free_port, loopback_links
from tests.sim_helpers import simulator

MOVED = re.compile(r"t=\S+ (armed|takeoff|mode )")  # the simulator's log of what the vehicle was asked to do


def statrack(*argv: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.cli", *argv], capture_output=True, text=True,
                          timeout=timeout)


def _mavsdk_spelling(url: str) -> str:
    scheme, host, port = url.split(":")
    return f"{ {'udpin': 'udpin', 'tcp': 'tcpout'}[scheme]}://{host}:{port}"


@pytest.mark.slow
@pytest.mark.parametrize("autopilot, link", [("px4", "pymavlink"), ("px4", "mavsdk"), ("ardupilot", "pymavlink"),
                                             ("ardupilot", "mavsdk")])
def test_a_separately_started_simulator_is_flown_with_its_rendered_world(tmp_path, autopilot, link):
    sim_urls, urls = loopback_links(autopilot, 2)  # the API link and the camera's link
    report = tmp_path / "report.json"
    # each link gets the other library's spelling of the URL: both are accepted
    api = _mavsdk_spelling(urls[0]) if link == "pymavlink" else urls[0]
    with simulator(autopilot, sim_urls[0], tmp_path / "sim.log", "--mavlink", sim_urls[1], "--lockstep",
                   "--boot-time", "3"):
        proc = statrack("fly", "--connect", api, "--source", f"sim:{urls[1]}", "--autopilot", autopilot,
                        "--link", link, "--tracker", "truth", "--lockstep", "--seconds", "20", "--height", "10",
                        "--distance", "10", "--no-record", "--report", str(report))
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(report.read_text())
    assert r["end_state"] == "hold" and r["simulated"] and r["lockstep"], r
    assert r["in_view_fraction"] >= 0.95 and r["distance_error_m"]["rms"] < 2.5, r
    assert 20 * 20 <= r["frames"] <= 20 * 20 + 2  # the camera at 20 Hz of simulated time, and the follow's first


@pytest.fixture(scope="module")
def autopilot(tmp_path_factory):
    """One PX4 simulator for the pre-flight checks, logging every arm, mode change and takeoff."""
    log = tmp_path_factory.mktemp("preflight") / "sim.log"
    sim_urls, urls = loopback_links("px4", 1)
    with simulator("px4", sim_urls[0], log, "--boot-time", "1"):
        yield urls[0], log
    assert not MOVED.findall(log.read_text()), "a failed pre-flight check must not move the vehicle"


@pytest.fixture
def frames(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    rng = np.random.default_rng(3)
    for k in range(5):
        cv2.imwrite(str(folder / f"{k:04d}.png"), rng.integers(0, 255, (120, 160, 3), dtype=np.uint8))
    return folder


def _refused(proc: subprocess.CompletedProcess, says: str) -> None:
    lines = [line for line in proc.stderr.splitlines() if line.startswith("statrack fly: error: ")]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert len(lines) == 1 and says in lines[0], proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr


def _fly(url, *argv):
    return statrack("fly", "--connect", url, "--no-record", "--report", "unused.json", *argv, timeout=120)


def test_a_missing_video_file_is_refused(autopilot, tmp_path):
    _refused(_fly(autopilot[0], "--source", str(tmp_path / "none.mp4"), "--box", "1,1,5,5"),
             "no such video file")


def test_an_empty_image_folder_is_refused(autopilot, tmp_path):
    (tmp_path / "empty").mkdir()
    _refused(_fly(autopilot[0], "--source", str(tmp_path / "empty"), "--box", "1,1,5,5"), "no images")


def test_an_unreachable_camera_url_is_refused(autopilot):
    port = free_port()  # nothing serves it
    _refused(_fly(autopilot[0], "--source", f"rtsp://127.0.0.1:{port}/camera", "--box", "1,1,5,5"),
             "delivered no frame")


def test_a_box_outside_the_frame_is_refused(autopilot, frames):
    _refused(_fly(autopilot[0], "--source", str(frames), "--box", "150,100,20,30"),
             "does not lie inside the 160x120 frame")


def test_a_missing_or_corrupt_checkpoint_is_refused(autopilot, frames, tmp_path):
    _refused(_fly(autopilot[0], "--source", str(frames), "--box", "10,10,20,20", "--tracker",
                  str(tmp_path / "none.pt")), "checkpoint not found")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x80\x02 not a checkpoint")
    _refused(_fly(autopilot[0], "--source", str(frames), "--box", "10,10,20,20", "--tracker", str(corrupt)),
             "not a readable checkpoint")


def test_untrained_weights_are_refused_unless_allowed(autopilot, frames):
    _refused(_fly(autopilot[0], "--source", str(frames), "--box", "10,10,20,20", "--tracker", "statrack_tiny"),
             "no trained weights")


def test_an_unreachable_autopilot_is_refused(frames):
    port = free_port()  # no autopilot listens here
    _refused(_fly(f"tcpout://127.0.0.1:{port}", "--source", str(frames), "--box", "10,10,20,20", "--tracker",
                  "opencv-mil"), f"127.0.0.1:{port}")


def test_a_bad_url_is_refused_before_anything_loads(frames):
    _refused(_fly("udpin://0.0.0.0", "--source", str(frames), "--box", "10,10,20,20"), "no port")
    _refused(_fly("udpin:0.0.0.0:14540", "--source", "sim:http://x:1"), "unknown MAVLink URL scheme")


@pytest.mark.slow
def test_an_image_folder_plays_at_its_rate_and_its_end_ends_the_follow(tmp_path):
    """A folder of 30 frames at 10 frames/s: 3 s of footage, then the follow ends with the end
    action (here: land), not by the lost-target ladder however long --seconds is."""
    folder = tmp_path / "clip"
    folder.mkdir()
    rng = np.random.default_rng(5)
    background = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    for k in range(30):
        image = background.copy()
        image[40:70, 40 + k:70 + k] = (20, 200, 240)  # a patch drifting right
        cv2.imwrite(str(folder / f"{k:04d}.png"), image)
    sim_urls, urls = loopback_links("px4", 1)
    report = tmp_path / "report.json"
    with simulator("px4", sim_urls[0], tmp_path / "sim.log", "--boot-time", "1"):
        proc = statrack("fly", "--connect", urls[0], "--source", str(folder), "--source-fps", "10", "--box",
                        "40,40,30,30", "--tracker", "opencv-mil", "--height", "3", "--seconds", "60", "--end", "land",
                        "--no-record", "--report", str(report), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(report.read_text())
    kinds = [e["kind"] for e in r["safety_events"]]
    assert r["end_state"] == "landing" and "source_ended" in kinds, r["safety_events"]
    assert not [k for k in kinds if k.startswith("target_lost")], r["safety_events"]
    assert 20 <= r["frames"] <= 30  # played at 10 frames/s, not as fast as the tracker reads
    assert "no --camera calibration" in proc.stderr  # the assumed geometry is said


def test_a_dry_run_flies_on_the_ground_and_sends_nothing_that_moves(autopilot, tmp_path):
    """Camera, tracker, filters, controller and governor run and are recorded; the simulator's
    log (the module fixture checks it) shows no arm, mode change or take-off, and the link's own
    MAVLink log no setpoint."""
    from pymavlink import mavutil

    folder = tmp_path / "clip"
    folder.mkdir()
    rng = np.random.default_rng(8)
    background = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    for k in range(30):
        image = background.copy()
        image[40:70, 40 + k:70 + k] = (20, 200, 240)
        cv2.imwrite(str(folder / f"{k:04d}.png"), image)
    report, tlog, plot = tmp_path / "report.json", tmp_path / "link.tlog", tmp_path / "flight.png"
    proc = statrack("fly", "--connect", autopilot[0], "--dry-run", "--source", str(folder), "--source-fps", "10",
                    "--box", "40,40,30,30", "--tracker", "opencv-mil", "--seconds", "30", "--record",
                    str(tmp_path / "flight.mcap"), "--tlog", str(tlog), "--plot", str(plot), "--report", str(report),
                    timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(report.read_text())
    assert r["dry_run"] and r["setpoints_on_the_wire"] == 0 and r["setpoints_sent"] > 20, r
    assert r["frames"] >= 20 and "source_ended" in [e["kind"] for e in r["safety_events"]]
    assert "dry run: would arm and take off" in proc.stderr and "would stream velocity setpoints" in proc.stderr
    log = mavutil.mavlink_connection(str(tlog))
    sent = set()
    while (msg := log.recv_msg()) is not None:
        sent.add(msg.get_type())
    assert "HEARTBEAT" in sent  # the log does hold the link's traffic
    assert not sent & {"SET_POSITION_TARGET_LOCAL_NED", "SET_MODE"}, sent
    assert plot.stat().st_size > 10_000
