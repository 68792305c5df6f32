"""Geometry from a reported gimbal: GIMBAL_DEVICE_ATTITUDE_STATUS and MOUNT_STATUS as real MAVLink
bytes into the companion's reading (both yaw frames, the spec's legacy flags, implausible reports
refused), the time history the geometry reads at a frame's capture time, ground points from the
gimbal's attitude against an independent projection (cv2.projectPoints, a calibrated distorted
camera), the simulator's gimbal model, and the simulator's own camera: a point it sees through its
stabilised gimbal is put back on the ground by the companion to a millimetre with the gimbal's
reports, and metres off with the fixed mount."""

from __future__ import annotations

import io
import json
import logging
import math
import os
from dataclasses import replace

import cv2
import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from companion.camera_calibration import camera_from_options  # noqa: E402
from companion.control import FollowConfig  # noqa: E402
from companion.filter import FilterConfig  # noqa: E402
from companion.geometry import CameraModel  # noqa: E402
from companion.gimbal import (EARTH, VEHICLE, GimbalAttitude, GimbalHistory, euler_from_quaternion,  # noqa: E402
                              from_gimbal_device_attitude_status, from_mount_status, parse_gimbal_message,
                              quaternion_from_euler)
from companion.pipeline import FollowPipeline, Pose  # noqa: E402
from companion.safety import SafetyConfig  # noqa: E402
from sim_bridge.camera import Camera, CameraConfig  # noqa: E402
from sim_bridge.camera import Pose as SimPose  # noqa: E402
from sim_bridge.gimbal import GimbalConfig, GimbalReports, SimGimbal  # noqa: E402
from sim_bridge.world import World, WorldConfig  # noqa: E402

D = math.radians
VEHICLE_FRAME_FLAGS = 4 | 8 | 32  # ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME
EARTH_FRAME_FLAGS = 4 | 8 | 16 | 64  # ... | YAW_LOCK | YAW_IN_EARTH_FRAME
CALIBRATED = CameraModel(1280, 720, 80.0, -30.0, False, fx=900.0, fy=905.0, cx=650.0, cy=350.0,
                         distortion=(-0.12, 0.03, 0.0012, -0.0008, -0.004))


def wire(send) -> list:
    """What `send(mav)` puts on the wire, parsed back from the bytes by a separate MAVLink parser."""
    out = io.BytesIO()
    send(mavlink.MAVLink(out, srcSystem=1, srcComponent=1))
    return mavlink.MAVLink(None).parse_buffer(out.getvalue()) or []


def device_status(q, flags: int):
    return wire(lambda m: m.gimbal_device_attitude_status_send(0, 0, 1234, flags, q, 0.0, 0.0, 0.0, 0))[0]


def mount_status(pitch_cd: int, roll_cd: int, yaw_cd: int):
    return wire(lambda m: m.mount_status_send(0, 0, pitch_cd, roll_cd, yaw_cd, 2))[0]


# -- reading the messages --------------------------------------------------------------------------

@pytest.mark.parametrize("angles", [(0.0, -45.0, 0.0), (3.0, -60.0, 25.0), (-10.0, 20.0, -170.0), (0.0, -89.0, 90.0)])
def test_quaternion_and_euler_angles_are_inverse(angles):
    roll, pitch, yaw = (D(a) for a in angles)
    q = quaternion_from_euler(roll, pitch, yaw)
    assert math.isclose(sum(v * v for v in q), 1.0, abs_tol=1e-12)
    assert euler_from_quaternion(q) == pytest.approx((roll, pitch, yaw), abs=1e-9)


def test_a_pure_pitch_quaternion_is_that_pitch():
    half = D(-45.0) / 2
    assert euler_from_quaternion((math.cos(half), 0.0, math.sin(half), 0.0)) == pytest.approx((0.0, D(-45), 0.0))


def test_vehicle_frame_yaw_is_added_to_the_vehicles_yaw():
    msg = device_status(quaternion_from_euler(D(2), D(-60), D(10)), VEHICLE_FRAME_FLAGS)
    att = from_gimbal_device_attitude_status(msg)
    assert att.yaw_frame == VEHICLE
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((D(2), D(-60), D(10)), abs=1e-6)  # float32 on the wire
    assert att.earth(D(30)) == pytest.approx((D(2), D(-60), D(40)), abs=1e-6)
    assert att.earth(D(175))[2] == pytest.approx(D(-175), abs=1e-6)  # wrapped


def test_earth_frame_yaw_is_the_gimbals_own():
    msg = device_status(quaternion_from_euler(0.0, D(-50), D(-120)), EARTH_FRAME_FLAGS)
    att = from_gimbal_device_attitude_status(msg)
    assert att.yaw_frame == EARTH
    assert att.earth(D(30)) == pytest.approx((0.0, D(-50), D(-120)), abs=1e-6)
    assert att.earth(D(-80)) == att.earth(D(30))


@pytest.mark.parametrize("flags, frame", [(16, EARTH), (4 | 8, VEHICLE), (0, VEHICLE), (16 | 32, VEHICLE),
                                          (64, EARTH)])
def test_the_yaw_frame_follows_the_spec_including_its_legacy_yaw_lock_rule(flags, frame):
    # neither frame flag: YAW_LOCK set is North, clear is the vehicle's heading; a frame flag wins
    assert from_gimbal_device_attitude_status(device_status(quaternion_from_euler(0, D(-45), D(5)), flags)).yaw_frame \
        == frame


@pytest.mark.parametrize("q, flags", [((math.nan, 0.0, 0.0, 0.0), 32), ((2.0, 0.0, 0.0, 0.0), 32),
                                      ((0.0, 0.0, 0.0, 0.0), 32), ((1.0, 0.0, 0.0, 0.0), 32 | 64),
                                      ((math.inf, 0.0, 0.0, 0.0), 64)])
def test_implausible_device_reports_are_refused(q, flags):
    assert from_gimbal_device_attitude_status(device_status(q, flags)) is None


def test_mount_status_is_centidegrees_pitch_roll_yaw_with_yaw_relative_to_the_vehicle():
    att = parse_gimbal_message(mount_status(-4500, 150, 1000))
    assert att.yaw_frame == VEHICLE
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((D(1.5), D(-45), D(10)))
    assert att.earth(D(90)) == pytest.approx((D(1.5), D(-45), D(100)))
    assert parse_gimbal_message(mount_status(-9000, 0, -18000)).pitch == pytest.approx(D(-90))


@pytest.mark.parametrize("pointing", [(473977420, 85455940, 48800), (-9001, 0, 0), (0, 18001, 0), (0, 0, 36001)])
def test_mount_status_angles_no_gimbal_has_are_refused(pointing):
    # very old ArduPilot put a GPS point's latitude and longitude in these fields
    assert from_mount_status(mount_status(*pointing)) is None


def test_other_messages_are_not_gimbal_reports():
    hb = wire(lambda m: m.heartbeat_send(2, 12, 0, 0, 0))[0]
    assert parse_gimbal_message(hb) is None


# -- the history the geometry reads ----------------------------------------------------------------

def test_history_interpolates_holds_for_a_second_then_falls_back_with_one_log_line(caplog):
    h = GimbalHistory(max_age_s=1.0)
    with caplog.at_level(logging.INFO, logger="companion.gimbal"):
        assert h.at(5.0) is None  # nothing reported yet
        h.add(10.0, GimbalAttitude(0.0, D(-40), D(170), VEHICLE))
        h.add(10.1, GimbalAttitude(0.0, D(-50), D(-170), VEHICLE))
        mid = h.at(10.05)
        assert mid.pitch == pytest.approx(D(-45))
        assert abs(math.remainder(mid.yaw - D(180), 2 * math.pi)) < 1e-9  # the short way round, through 180
        assert h.at(10.9).pitch == pytest.approx(D(-50))  # the newest held
        assert h.at(9.5).pitch == pytest.approx(D(-40))  # the oldest, within a second
        for t in (11.2, 11.3, 12.0, 30.0):
            assert h.at(t) is None  # older than a second at the frame: the fixed mount
    texts = [r.getMessage() for r in caplog.records]
    assert sum("uses the fixed mount" in t for t in texts) == 1
    assert sum("uses the gimbal's reported attitude" in t for t in texts) == 1
    assert sum("falls back to the fixed mount" in t for t in texts) == 1, texts
    assert (h.reports, h.used, h.fallbacks) == (2, 3, 5)


def test_history_does_not_interpolate_across_a_change_of_yaw_frame_or_a_gap():
    h = GimbalHistory(max_age_s=1.0)
    h.add(1.0, GimbalAttitude(0.0, D(-45), D(10), VEHICLE))
    h.add(1.2, GimbalAttitude(0.0, D(-45), D(90), EARTH))
    assert h.at(1.05).yaw_frame == VEHICLE and h.at(1.15).yaw_frame == EARTH
    h.add(5.0, GimbalAttitude(0.0, D(-30), D(90), EARTH))
    assert h.at(3.1) is None  # more than a second from both neighbours
    assert h.at(4.5).pitch == pytest.approx(D(-30))


# -- ground points from the gimbal -----------------------------------------------------------------

def test_gimbal_attitude_gives_the_ground_point_and_the_fixed_mount_does_not():
    """A non-default camera (1280x720, 62 deg, body-fixed mount at -30 deg) on a vehicle pitched
    15 deg forward, its gimbal at -60 deg below the horizon: the image centre is on the ground at
    h / tan(60 deg) along the camera's heading."""
    cam = camera_from_options(62.0, -30.0, 1280, 720, gimbal=False)
    vehicle = np.array([4.0, -3.0, -20.0])
    roll, pitch, yaw = 0.0, D(-15), D(30)
    gimbal = GimbalAttitude(0.0, D(-60), 0.0, VEHICLE)
    cx, cy = cam.principal_point
    point = cam.ground_point(cx, cy, vehicle, roll, pitch, yaw, camera_attitude=gimbal.earth(yaw))
    reach = 20.0 / math.tan(D(60))
    assert point == pytest.approx(vehicle[:2] + reach * np.array([math.cos(yaw), math.sin(yaw)]), abs=1e-9)
    fixed = cam.ground_point(cx, cy, vehicle, roll, pitch, yaw)  # -30 deg mount + 15 deg forward = 45 deg down
    assert fixed == pytest.approx(vehicle[:2] + 20.0 * np.array([math.cos(yaw), math.sin(yaw)]), abs=1e-9)
    assert np.hypot(*(fixed - point)) > 8.0
    stabilised = replace(cam, gimbal=True).ground_point(cx, cy, vehicle, roll, pitch, yaw)  # assumed at -30
    assert np.hypot(*(stabilised - point)) > 20.0


@pytest.mark.parametrize("frame", [VEHICLE, EARTH])
def test_calibrated_camera_ground_points_from_a_gimbal_match_cv2_projection(frame):
    """Off-centre pixels of a distorted camera: the companion's ground point projects back to the
    pixel through cv2.projectPoints with a rotation built independently (the camera's forward,
    right and down axes from the gimbal's pitch and earth-frame heading, roll zero)."""
    vehicle = np.array([0.0, 0.0, -15.0])
    vehicle_yaw = D(-35)
    att = GimbalAttitude(0.0, D(-52), D(12) if frame == VEHICLE else D(-23), frame)
    _, pitch, heading = att.earth(vehicle_yaw)
    assert heading == pytest.approx(D(-23))
    forward = np.array([math.cos(pitch) * math.cos(heading), math.cos(pitch) * math.sin(heading), -math.sin(pitch)])
    right = np.array([-math.sin(heading), math.cos(heading), 0.0])
    r_ned_from_cam = np.column_stack([right, np.cross(forward, right), forward])
    rvec, _ = cv2.Rodrigues(r_ned_from_cam.T)
    tvec = -r_ned_from_cam.T @ vehicle
    for u, v in ((100.0, 80.0), (640.0, 360.0), (1200.0, 650.0), (300.0, 600.0)):
        point = CALIBRATED.ground_point(u, v, vehicle, D(8), D(-12), vehicle_yaw, camera_attitude=att.earth(vehicle_yaw))
        pixel, _ = cv2.projectPoints(np.array([[point[0], point[1], 0.0]]), rvec, tvec, CALIBRATED.camera_matrix(),
                                     np.array(CALIBRATED.distortion))
        assert pixel.ravel() == pytest.approx((u, v), abs=1e-3)


def test_the_pipeline_uses_the_poses_gimbal_and_the_recording_keeps_it():
    cam = CameraModel(mount_pitch_deg=-45.0)
    gimbal = GimbalAttitude(0.0, D(-70), D(5), VEHICLE)
    pose = Pose((0.0, 0.0, -12.0), D(3), D(-6), D(40), gimbal)
    again = Pose.from_dict(json.loads(json.dumps(pose.to_dict())))
    assert again == pose
    assert "gimbal" not in Pose((0.0, 0.0, -12.0), 0.0, 0.0, 0.0).to_dict()  # as every recording before gimbals
    assert Pose.from_dict({"position_ned": [0, 0, -12], "roll": 0, "pitch": 0, "yaw": 0}).gimbal is None
    points = {}
    for name, p in (("gimbal", pose), ("mount", replace(pose, gimbal=None))):
        pipeline = FollowPipeline(cam, FollowConfig(), SafetyConfig(), FilterConfig())
        points[name] = pipeline.measure(1.0, (300.0, 220.0, 40.0, 40.0), 1.0, p).ground_point
    expected = cam.ground_point(320.0, 240.0, np.array([0.0, 0.0, -12.0]), 0, 0, 0,
                                camera_attitude=gimbal.earth(D(40)))
    assert points["gimbal"] == pytest.approx(tuple(expected), abs=1e-9)
    assert np.hypot(*(np.subtract(points["gimbal"], points["mount"]))) > 5.0


# -- the simulator's gimbal and camera -------------------------------------------------------------

def test_the_simulated_gimbal_holds_pitch_follows_yaw_with_a_lag_and_obeys_commands():
    g = SimGimbal(GimbalConfig(pitch_deg=-45.0, yaw_time_constant_s=0.3, max_rate_deg_s=120.0))
    for _ in range(30):  # the vehicle turns to 30 deg at once; 0.3 s later the gimbal is ~2/3 of the way
        g.step(0.01, D(30))
    assert math.degrees(g.yaw) == pytest.approx(30 * (1 - math.exp(-1)), abs=1.0)
    assert g.earth()[:2] == (0.0, D(-45))
    for _ in range(300):
        g.step(0.01, D(30))
    assert g.yaw == pytest.approx(D(30), abs=1e-4)
    assert g.command(-60.0, math.nan, 0)
    g.step(0.1, D(30))
    assert math.degrees(g.pitch) == pytest.approx(-57.0)  # slewed at 120 deg/s
    g.step(0.1, D(30))
    assert math.degrees(g.pitch) == pytest.approx(-60.0)
    assert g.command(math.nan, 100.0, 16)  # yaw locked to 100 deg from North
    for _ in range(300):
        g.step(0.01, D(-50))
    assert math.degrees(g.yaw) == pytest.approx(100.0, abs=0.01)
    assert not g.command(-120.0, math.nan, 0)  # beyond its pitch range: refused


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_the_simulators_reports_read_the_same_on_both_sides(personality):
    """The simulator's report, as bytes, gives the companion and the camera bridge the same camera
    orientation: GIMBAL_DEVICE_ATTITUDE_STATUS in the vehicle frame (follow) and the earth frame
    (yaw lock), MOUNT_STATUS in centidegrees."""
    for lock in (False, True):
        g = SimGimbal(GimbalConfig(pitch_deg=-38.0), vehicle_yaw=D(50))
        if lock:
            g.command(math.nan, -140.0, 16)
        for _ in range(100):
            g.step(0.01, D(20))
        vehicle_yaw = D(20)
        if personality == "px4":
            msg = wire(lambda m: g.send_device_attitude_status(m, 5000, vehicle_yaw, 0.0))[0]
        else:
            msg = wire(lambda m: g.send_mount_status(m, vehicle_yaw))[0]
        companion = parse_gimbal_message(msg).earth(vehicle_yaw)
        reports = GimbalReports()
        reports.add(5.0, msg)
        bridge = reports.earth_at(5.0, vehicle_yaw)
        tol = 1e-6 if personality == "px4" else D(0.01)  # MOUNT_STATUS is whole centidegrees
        assert companion == pytest.approx(bridge, abs=1e-9)
        assert companion == pytest.approx(g.earth(), abs=tol)


def test_the_simulators_camera_on_its_gimbal_is_seen_right_only_with_the_gimbals_reports():
    """The simulator's own camera on its stabilised gimbal, the vehicle braking (nose 8 deg up),
    rolled 6 deg right and turning (the gimbal's yaw a little behind), the gimbal pitched to -60 deg: a
    ground point the camera sees at some pixel comes back from the companion's geometry to a
    millimetre with the reported gimbal; the fixed mount (stabilised at -45 deg, or fixed to the
    body) puts it metres away."""
    cfg = CameraConfig()
    camera = Camera(World.build(WorldConfig(seed=1)), cfg)
    g = SimGimbal(GimbalConfig(pitch_deg=-45.0), vehicle_yaw=D(10))
    g.command(-60.0, math.nan, 0)
    for step in range(60):  # the vehicle yaws at 40 deg/s
        g.step(0.01, D(10 + 0.4 * step))
    vehicle_yaw = D(10 + 0.4 * 59)
    msg = wire(lambda m: g.send_device_attitude_status(m, 600, vehicle_yaw, D(40)))[0]
    reports = GimbalReports()
    reports.add(0.6, msg)
    pose = SimPose(0.6, np.array([3.0, 2.0, -15.0]), roll=D(6), pitch=D(8), yaw=vehicle_yaw,
                   camera_attitude=reports.earth_at(0.6, vehicle_yaw))
    companion = CameraModel(cfg.width, cfg.height, cfg.hfov_deg, cfg.mount_pitch_deg, cfg.gimbal)
    att = parse_gimbal_message(msg)
    errors = {"gimbal": [], "stabilised mount": [], "body-fixed mount": []}
    for ground in ([12.0, 4.0], [9.0, 9.0], [14.0, -2.0]):
        pixel, depth = camera.project(np.array([[*ground, 0.0]]), pose)
        u, v = pixel[0]
        assert depth[0] > 0 and 0 <= u < cfg.width and 0 <= v < cfg.height
        for name, model, orientation in (("gimbal", companion, att.earth(vehicle_yaw)),
                                         ("stabilised mount", companion, None),
                                         ("body-fixed mount", replace(companion, gimbal=False), None)):
            point = model.ground_point(u, v, pose.position_ned, pose.roll, pose.pitch, pose.yaw,
                                       camera_attitude=orientation)
            errors[name].append(float(np.hypot(*(point - ground))))
    assert max(errors["gimbal"]) < 1e-3, errors
    assert min(errors["stabilised mount"]) > 2.0 and min(errors["body-fixed mount"]) > 4.0, errors
