"""Flying with a reported gimbal, end to end against the embedded simulator (real processes, real
MAVLink on loopback).

- `statrack fly --sim --gimbal --lockstep --tracker truth`: the simulator's vehicle carries a
  stabilised gimbal and reports it (PX4: GIMBAL_DEVICE_ATTITUDE_STATUS), its camera renders from
  those reports, and the companion's geometry uses them for every frame. The follow works as one
  without a gimbal does, the recording keeps each frame's gimbal so the replay is exact, and on
  the recorded frames the ground point from the gimbal is measurably better than the one a camera
  fixed to the body would give (the assumption without the gimbal's reports).
- The pymavlink link and the camera bridge read the same gimbal on both personalities (ArduPilot:
  MOUNT_STATUS, asked for) and follow a MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

from companion.clock import MonotonicClock
from companion.commands.sim import loopback_links
from companion.geometry import CameraModel
from companion.pipeline import Pose
from companion.recording_reader import read_recording
from companion.replay import RECORDED, replay
from companion.topics import MEASUREMENT
from companion.vehicle.pymavlink_link import PymavlinkLink
from sim_bridge.bridge import SimCameraBridge
from sim_bridge.world import World, WorldConfig
from tests.sim_helpers import simulator

pytestmark = pytest.mark.slow
D = math.radians


@pytest.fixture(scope="module")
def gimbal_flight(tmp_path_factory):
    root = tmp_path_factory.mktemp("gimbal")
    report, flight = root / "report.json", root / "flight.mcap"
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "fly", "--sim", "--gimbal", "--lockstep",
                           "--tracker", "truth", "--seconds", "10", "--seed", "4", "--sim-boot-time", "2",
                           "--height", "10", "--distance", "10", "--record", str(flight), "--record-format", "none",
                           "--report", str(report), "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(report.read_text()), read_recording(flight), proc.stderr


def test_the_follow_works_on_the_gimbal_and_the_link_says_it_used_it(gimbal_flight):
    r, rec, log = gimbal_flight
    assert r["end_state"] == "hold" and not r["safety_events"], r
    # the bars a flight without a gimbal clears (tests/test_fly_sim.py); this seed without --gimbal
    # flies distance RMS 1.646 m, with it 1.645 m (docs/flying.md)
    assert r["in_view_fraction"] >= 0.95 and r["distance_error_m"]["rms"] < 2.0, r
    assert r["frames"] == 10 * 20 + 1 and r["gimbal_frames"] == r["frames"], r
    assert "camera geometry uses the gimbal's reported attitude (vehicle yaw frame)" in log
    assert "fixed mount for 0" in log and "falls back" not in log, log[-2000:]
    poses = [Pose.from_dict(m["pose"]) for m in rec.of(MEASUREMENT)]
    assert poses and all(p.gimbal is not None for p in poses)
    assert all(p.gimbal.pitch == pytest.approx(D(-45), abs=1e-6) for p in poses)  # held against the vehicle's tilt
    assert max(abs(p.pitch) for p in poses) > D(1.0)  # ... which there was


def test_the_replay_of_a_gimbal_flight_is_exact(gimbal_flight):
    r, rec, _ = gimbal_flight
    out = replay(rec, RECORDED, progress=False, keep_rows=False).report
    assert out["setpoint_max_abs_diff"] == 0.0 and out["exact"], out
    assert out["distance_error_m"] == r["distance_error_m"]


def test_the_gimbals_reports_give_better_ground_points_than_a_body_fixed_mount(gimbal_flight):
    """Each recorded frame's true box, put on the ground three ways, against the true target
    position: with the recorded gimbal (what the flight did), with the camera model's stabilised
    fixed mount, and with the mount fixed to the body (vehicle attitude + -45 deg) while the
    simulator's camera is stabilised. The box centre is not the target's centre exactly, so even
    the right orientation leaves ~0.3 m."""
    _, rec, _ = gimbal_flight
    cam = CameraModel(**rec.config["camera"])
    body = replace(cam, gimbal=False)
    errors: dict[str, list[float]] = {"gimbal": [], "stabilised mount": [], "body-fixed mount": []}
    for m in rec.of(MEASUREMENT):
        truth = rec.truth.get(int(m["frame_index"]))
        if not truth or not truth.get("box"):
            continue
        pose = Pose.from_dict(m["pose"])
        u, v = cam.box_foot(tuple(truth["box"]))
        for name, model, orientation in (("gimbal", cam, pose.camera_attitude()), ("stabilised mount", cam, None),
                                         ("body-fixed mount", body, None)):
            point = model.ground_point(u, v, np.array(pose.position_ned), pose.roll, pose.pitch, pose.yaw,
                                       camera_attitude=orientation)
            if point is not None:
                errors[name].append(float(np.hypot(*(point - truth["target_ned"][:2]))))
    mean = {k: float(np.mean(v)) for k, v in errors.items()}
    worst = {k: float(np.max(v)) for k, v in errors.items()}
    assert len(errors["gimbal"]) > 190 and mean["gimbal"] < 0.6 and worst["gimbal"] < 1.0, (mean, worst)
    assert mean["body-fixed mount"] > 3 * mean["gimbal"] and worst["body-fixed mount"] > 3.0, (mean, worst)
    # this gimbal holds the mount's pitch and follows the heading closely: the stabilised mount the
    # camera model assumes is nearly as good here (test_gimbal.py tilts the gimbal away from it)
    assert mean["stabilised mount"] < 0.6, mean


def _until(predicate, deadline_s: float, what: str):
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out after {deadline_s:.0f} s waiting for {what}")


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_link_and_camera_read_the_simulators_gimbal_and_follow_a_pitch_command(tmp_path, autopilot):
    sim_urls, urls = loopback_links(autopilot, 2)
    with simulator(autopilot, sim_urls[0], tmp_path / "sim.log", "--gimbal", "--boot-time", "2", "--speed", "2",
                   "--mavlink", sim_urls[1]):
        clock = MonotonicClock()
        link = PymavlinkLink(urls[0], autopilot, clock=clock)
        bridge = SimCameraBridge(urls[1], World.build(WorldConfig(seed=1)), images=False)
        try:
            link.connect(timeout=30.0)
            first = _until(lambda: link.gimbal_at(clock.now()), 15.0, "the gimbal's first report on the link")
            assert (first.roll, first.pitch) == pytest.approx((0.0, D(-45)), abs=D(0.02))
            assert first.yaw_frame == "vehicle" and abs(first.yaw) < D(0.5)
            frame = _until(lambda: (f := bridge.read()) is not None and f.pose.camera_attitude is not None and f,
                           15.0, "a frame rendered from the gimbal")
            assert frame.pose.camera_attitude[1] == pytest.approx(D(-45), abs=D(0.02))
            result = link.command(1000, -62.0, math.nan, math.nan, math.nan, 0, 0, 0)  # DO_GIMBAL_MANAGER_PITCHYAW
            assert result == 0, result
            _until(lambda: (g := link.gimbal_at(clock.now())) is not None and abs(g.pitch - D(-62)) < D(0.05),
                   10.0, "the link to see the commanded pitch")
            _until(lambda: (f := bridge.read()) is not None and f.pose.camera_attitude is not None
                   and abs(f.pose.camera_attitude[1] - D(-62)) < D(0.05), 10.0, "the camera to render it")
            assert link.gimbal.refused == 0
        finally:
            bridge.close()
            link.close()

