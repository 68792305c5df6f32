"""End-to-end follow missions in the embedded simulator, and one test per safety rule.

The simulator runs as its own process with three links (companion, camera bridge, ground
station); the mission runs here. The simulator's true box is the tracker unless a test says
otherwise, so control is judged apart from tracking.
"""

import math
import threading
import time

import numpy as np
import pytest

from companion.commands.sim import loopback_links
from companion.control import FollowConfig
from companion.geometry import CameraModel
from companion.mission import Mission, MissionConfig, TruthTracker
from companion.safety import SafetyConfig
from companion.sources import SimulatedCamera
from companion.vehicle.pymavlink_link import PymavlinkLink
from sim_bridge.bridge import SimCameraBridge
from sim_bridge.camera import CameraConfig
from sim_bridge.world import World, WorldConfig
from tests.sim_helpers import Client, simulator

pytestmark = pytest.mark.slow
HEIGHT = DISTANCE = 10.0
BOOT = {"px4": 2.0, "ardupilot": 4.0}


def fly(tmp_path, autopilot="px4", seconds=15.0, tracker=None, safety=None, fault=None, fault_after=6.0,
        end_action="hold", world_kw=None, link_cls=PymavlinkLink):
    sim_urls, urls = loopback_links(autopilot, 3)  # companion, camera bridge, ground station
    extra = ["--boot-time", str(BOOT[autopilot])]
    for url in sim_urls[1:]:
        extra += ["--mavlink", url]
    result = {}
    with simulator(autopilot, sim_urls[0], tmp_path / "sim.log", *extra, killed_by_test=fault is _kill) as proc:
        if autopilot == "ardupilot":
            time.sleep(0.8)
        world = World.build(WorldConfig(seed=3, start_ne=(DISTANCE, 0.0), start_delay_s=BOOT[autopilot] + 12.0,
                                        cruise_speed=3.0, **(world_kw or {})))
        cam = CameraConfig()
        source = SimulatedCamera(SimCameraBridge(urls[1], world, cam))
        link = link_cls(urls[0], autopilot)
        gcs = Client(urls[2], sysid=255)
        cfg = MissionConfig(seconds=seconds, end_action=end_action, follow=FollowConfig(standoff_m=DISTANCE,
                                                                                        height_m=HEIGHT),
                            safety=safety or SafetyConfig(), ready_timeout_s=60)
        mission = Mission(link, source, tracker or TruthTracker(), CameraModel(cam.width, cam.height, cam.hfov_deg,
                                                                              cam.mount_pitch_deg), cfg)

        def inject():
            while mission.phase != "follow" and not mission.stop.is_set():
                time.sleep(0.05)
            time.sleep(fault_after)
            result["fault_time"] = time.monotonic() - mission.t0
            fault(proc=proc, mission=mission, source=source, gcs=gcs, link=link)

        if fault:
            threading.Thread(target=inject, daemon=True).start()
        try:
            result["report"] = mission.run()
            result["gcs"] = gcs
            if proc.poll() is None:  # the mode as it is now, after the mission (unless the test killed it)
                gcs.autopilot_heartbeat = None
                result["mode_after"] = gcs.wait_until(lambda: gcs.latest("HEARTBEAT"), timeout=5,
                                                      what="autopilot heartbeat")
            if fault and "after" in fault.__dict__:
                fault.after(gcs=gcs, link=link)
        finally:
            gcs.close()
            link.close()
            source.close()
    return result


def kinds(report):
    return [e["kind"] for e in report["safety_events"]]


def test_truth_tracker_follows_in_px4(tmp_path):
    r = fly(tmp_path, "px4", seconds=30.0)["report"]
    assert r["end_state"] == "hold", r
    assert r["in_view_fraction"] >= 0.98 and r["distance_error_m"]["rms"] < 2.0, r
    assert abs(r["height_error_m"]["mean"]) < 0.5
    assert r["setpoint_rate_hz"] >= 19.0 and r["latency_ms"]["p99"] < 250
    assert not [k for k in kinds(r) if k not in ("stale",)], r["safety_events"]


def test_truth_tracker_follows_in_ardupilot(tmp_path):
    r = fly(tmp_path, "ardupilot", seconds=25.0)["report"]
    assert r["end_state"] == "hold", r
    assert r["in_view_fraction"] >= 0.95 and r["distance_error_m"]["rms"] < 2.5, r


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_truth_tracker_follows_through_mavsdk(tmp_path, autopilot):
    from companion.vehicle.mavsdk_link import MavsdkLink

    r = fly(tmp_path, autopilot, seconds=20.0, link_cls=MavsdkLink)["report"]
    assert r["end_state"] == "hold", r
    assert r["in_view_fraction"] >= 0.95 and r["distance_error_m"]["rms"] < 2.5, r
    assert r["setpoint_rate_hz"] >= 19.0


def test_spiking_tracker_drives_the_mission(tmp_path):
    from tracker.factory import create_tracker

    r = fly(tmp_path, "px4", seconds=10.0, tracker=create_tracker("statrack_tiny"),
            safety=SafetyConfig(coast_s=1.0, stop_s=3.0, hold_s=30.0))["report"]
    assert r["frames"] > 20 and r["tracker_iou_mean"] is not None and r["setpoints_sent"] > 50
    assert r["end_state"] in ("hold",), r


def _switch_to_position_mode(gcs, **_):
    assert gcs.command(176, 1, 3) == 0  # a pilot takes over in POSCTL


def test_operator_takeover_releases_for_good(tmp_path):
    res = fly(tmp_path, "px4", seconds=14.0, fault=_switch_to_position_mode)
    r = res["report"]
    assert r["end_state"] == "released to the operator" and "takeover" in kinds(r)
    takeover = next(e for e in r["safety_events"] if e["kind"] == "takeover")
    assert takeover["t"] - res["fault_time"] < 1.5
    gcs = res["gcs"]
    assert (res["mode_after"].custom_mode >> 16) & 0xFF == 3, "the companion must not take control back"


def _kill(proc, **_):
    proc.kill()


def test_autopilot_link_loss_is_detected_within_2s(tmp_path):
    res = fly(tmp_path, "px4", seconds=10.0, fault=_kill)
    lost = [e for e in res["report"]["safety_events"] if e["kind"] == "link_lost"]
    assert lost and lost[0]["t"] - res["fault_time"] <= 2.6


def _break_camera(source, **_):
    source.broken = True


def test_broken_camera_zeroes_velocity_then_holds(tmp_path):
    res = fly(tmp_path, "px4", seconds=12.0, fault=_break_camera,
              safety=SafetyConfig(coast_s=0.5, stop_s=2.0, hold_s=30.0))
    r = res["report"]
    stale = next(e for e in r["safety_events"] if e["kind"] == "stale")
    assert stale["t"] - res["fault_time"] <= 0.6
    assert "target_lost_hold" in kinds(r)


class _Blind(TruthTracker):
    """Sees the target, then (occluded, NaN or stalled) stops delivering usable boxes."""

    def __init__(self, mode):
        self.mode, self.blind = mode, False

    def update_from_truth(self, truth):
        if not self.blind:
            return super().update_from_truth(truth)
        if self.mode == "nan":
            return (math.nan, math.nan, math.inf, 5.0), 1.0
        if self.mode == "stall":
            time.sleep(1.5)
        return None, 0.0


def _blind(mission, **_):
    mission.tracker.blind = True


def test_occluded_target_runs_the_lost_ladder_to_landing(tmp_path):
    res = fly(tmp_path, "px4", seconds=20.0, tracker=_Blind("occluded"), fault=_blind, fault_after=4.0,
              safety=SafetyConfig(coast_s=0.5, stop_s=1.5, hold_s=4.0, lost_action="land"))
    r = res["report"]
    order = [k for k in kinds(r) if k.startswith("target_lost")]
    assert order == ["target_lost_stop", "target_lost_hold", "target_lost_final"], r["safety_events"]
    assert r["end_state"] == "landing"


def test_nan_from_the_tracker_never_reaches_the_vehicle(tmp_path):
    res = fly(tmp_path, "px4", seconds=10.0, tracker=_Blind("nan"), fault=_blind, fault_after=3.0,
              safety=SafetyConfig(coast_s=0.5, stop_s=2.0, hold_s=30.0))
    r = res["report"]
    assert "send_failed" not in kinds(r) and "target_lost_stop" in kinds(r)


def test_stalled_tracker_gives_zero_velocity(tmp_path):
    res = fly(tmp_path, "px4", seconds=10.0, tracker=_Blind("stall"), fault=_blind, fault_after=3.0)
    stale = [e for e in res["report"]["safety_events"] if e["kind"] == "stale" and e["t"] > res["fault_time"]]
    assert stale and stale[0]["t"] - res["fault_time"] <= 0.6


def test_crossing_the_geofence_returns_home(tmp_path):
    res = fly(tmp_path, "px4", seconds=40.0, safety=SafetyConfig(geofence_radius_m=25.0),
              world_kw={"pattern": "straight"})
    r = res["report"]
    assert "geofence" in kinds(r) and r["end_state"] == "returning", r["safety_events"]


def _ground_station_session(gcs, **_):
    """A ground station asks for the camera's capabilities, watches the status, then stops tracking.

    Like a real ground station it repeats an unanswered request: the first one can be lost while
    the simulator has not yet heard from the companion on its link, so it has nowhere to route it.
    Each wait has a deadline; none is a fixed sleep.
    """
    gcs.wait_heartbeat()  # a udpin endpoint can only answer once it has heard from the autopilot
    info = None
    deadline = time.monotonic() + 20.0
    while info is None and time.monotonic() < deadline:
        gcs.conn.mav.command_long_send(1, 191, 512, 0, 259, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE(CAMERA_INFORMATION)
        info = gcs.conn.recv_match(type="CAMERA_INFORMATION", blocking=True, timeout=1.0)
    _ground_station_session.info = info
    status = gcs.conn.recv_match(type="CAMERA_TRACKING_IMAGE_STATUS", blocking=True, timeout=10.0)
    _ground_station_session.status = status
    gcs.conn.mav.command_long_send(1, 191, 2010, 0, 0, 0, 0, 0, 0, 0, 0)  # MAV_CMD_CAMERA_STOP_TRACKING


def test_ground_station_sees_the_camera_and_stops_tracking(tmp_path):
    from companion.gcs import GroundStationInterface

    class WithGcs(PymavlinkLink):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.gcs = GroundStationInterface(self, 640, 480)

    # the mission takes its ground-station interface from the link here
    orig = Mission.__init__

    def init(self, link, *a, **kw):
        orig(self, link, *a, gcs=getattr(link, "gcs", None), **kw)

    Mission.__init__ = init
    try:
        res = fly(tmp_path, "px4", seconds=25.0, fault=_ground_station_session, fault_after=3.0, link_cls=WithGcs)
    finally:
        Mission.__init__ = orig
    info, status = _ground_station_session.info, _ground_station_session.status
    assert info is not None and info.flags & 1536 == 1536, "tracking point and rectangle capabilities"
    assert status is not None and status.tracking_status == 1 and 0 < status.point_x < 1
    r = res["report"]
    assert r["end_state"] == "stopped by ground station", r
    assert (res["mode_after"].custom_mode >> 24) & 0xFF == 3  # AUTO.LOITER: Hold
