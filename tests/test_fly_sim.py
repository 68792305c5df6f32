"""End-to-end follow missions in the embedded simulator, and one test per safety rule.

The simulator runs as its own process with three links (companion, camera bridge, ground
station); the mission runs here. The simulator's true box is the tracker unless a test says
otherwise, so control is judged apart from tracking.

The flights run in lockstep (the simulator advances only with the companion, tracking charged
5 ms a frame), so each one is the same on a fast idle machine and a slow busy one, and faults
are injected at a moment of simulated time by a thread that takes part in lockstep. The one
flight that measures a wall-clock reaction (detecting a dead simulator) runs in real time and
is marked `realtime`.
"""

import math

import numpy as np
import pytest

from companion.clock import LockstepClock, MonotonicClock
from companion.commands.fault_flight import wait_on_clock
from companion.commands.sim import loopback_links
from companion.control import FollowConfig
from companion.gcs import GroundStationInterface
from companion.gcs_link import GroundStationLink
from companion.geometry import CameraModel
from companion.mission import Mission, MissionConfig
from companion.safety import SafetyConfig
from companion.sources import SimulatedCamera
from companion.truth_score import TruthScore
from companion.truth_tracker import TruthTracker
from companion.vehicle.pymavlink_link import PymavlinkLink
from sim_bridge.bridge import SimCameraBridge
from sim_bridge.camera import CameraConfig
from sim_bridge.world import World, WorldConfig
from tests.sim_helpers import Client, simulator
from tracker.base import TrackResult
from tracker.threads import default_threads

pytestmark = pytest.mark.slow
HEIGHT = DISTANCE = 10.0
BOOT = {"px4": 2.0, "ardupilot": 4.0}


def wait_sim(clock, predicate, timeout_s: float, what: str, step_s: float = 0.05):
    """Poll on the mission's clock (the harness's poller; a timeout fails the test)."""
    try:
        return wait_on_clock(clock, predicate, timeout_s, what, step_s)
    except TimeoutError as exc:
        raise AssertionError(str(exc)) from None


def fly(tmp_path, autopilot="px4", seconds=15.0, tracker=None, safety=None, fault=None, fault_after=6.0,
        end_action="hold", world_kw=None, link_cls=PymavlinkLink, lockstep=True, ground_station=False):
    # companion, camera bridge, ground station, and the companion's own ground-station connection
    sim_urls, urls = loopback_links(autopilot, 4)
    # in lockstep time starts once both lockstep links (the vehicle's, the camera's) have joined
    extra = ["--boot-time", str(BOOT[autopilot])] + (["--lockstep", "--lockstep-clients", "2"] if lockstep else [])
    for url in sim_urls[1:]:
        extra += ["--mavlink", url]
    clock = LockstepClock(step_ms=10, latency_s=0.005) if lockstep else MonotonicClock()
    result = {}
    with simulator(autopilot, sim_urls[0], tmp_path / "sim.log", *extra, killed_by_test=fault is _kill) as proc:
        world = World.build(WorldConfig(seed=3, start_ne=(DISTANCE, 0.0), start_delay_s=BOOT[autopilot] + 12.0,
                                        cruise_speed=3.0, **(world_kw or {})))
        cam = CameraConfig()
        # the true box needs no image unless a tracker looks at it
        images = tracker is not None and not isinstance(tracker, TruthTracker)
        source = SimulatedCamera(SimCameraBridge(urls[1], world, cam, clock=clock, images=images), clock=clock)
        link = link_cls(urls[0], autopilot, clock=clock)
        gcs = Client(urls[2], sysid=255)
        cfg = MissionConfig(seconds=seconds, end_action=end_action, follow=FollowConfig(standoff_m=DISTANCE,
                                                                                        height_m=HEIGHT),
                            safety=safety or SafetyConfig(), ready_timeout_s=60)
        tracker = tracker or TruthTracker()
        if isinstance(tracker, _Blind):
            tracker.clock = clock  # it stalls in the mission's time
        gcs_link = interface = None
        if ground_station:  # the camera-tracking protocol: on the pymavlink link, else on a connection of its own
            gcs_link = link if isinstance(link, PymavlinkLink) else GroundStationLink(urls[3], clock)
            interface = GroundStationInterface(gcs_link, cam.width, cam.height)
        mission = Mission(link, source, tracker, CameraModel(cam.width, cam.height, cam.hfov_deg,
                                                             cam.mount_pitch_deg), cfg, clock=clock,
                          observer=TruthScore(DISTANCE, HEIGHT), gcs=interface)

        def inject():
            wait_sim(clock, lambda: mission.phase == "follow" or mission.stop.is_set(), 120.0, "the follow phase")
            clock.sleep(fault_after)
            if mission.stop.is_set():
                return
            result["fault_time"] = mission.t()
            fault(proc=proc, mission=mission, source=source, gcs=gcs, link=link, clock=clock)

        if fault:
            clock.start_thread(inject, name="fault")
        try:
            result["report"] = mission.run()
            result["gcs"] = gcs
            if proc.poll() is None:  # the mode as it is now, after the mission (unless the test killed it)
                gcs.autopilot_heartbeat = None
                with clock.participant():  # let the simulator run on for a fresh heartbeat
                    result["mode_after"] = wait_sim(clock, lambda: gcs.latest("HEARTBEAT"), 5.0, "autopilot heartbeat")
            if fault and "after" in fault.__dict__:
                fault.after(gcs=gcs, link=link)
            result["telemetry_times"] = link.history.times()
        finally:
            gcs.close()
            if gcs_link is not None and gcs_link is not link:
                gcs_link.close()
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
    # entering OFFBOARD takes PX4 the better part of a second: the follow starts from a fresh
    # measurement, so not even a stale-setpoint stop
    assert not kinds(r), r["safety_events"]


def test_truth_tracker_follows_in_ardupilot(tmp_path):
    r = fly(tmp_path, "ardupilot", seconds=25.0)["report"]
    assert r["end_state"] == "hold", r
    assert r["in_view_fraction"] >= 0.95 and r["distance_error_m"]["rms"] < 2.5, r


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_truth_tracker_follows_through_mavsdk(tmp_path, autopilot):
    from companion.vehicle.mavsdk_link import MavsdkLink

    result = fly(tmp_path, autopilot, seconds=20.0, link_cls=MavsdkLink)
    r = result["report"]
    assert r["end_state"] == "hold", r
    assert r["in_view_fraction"] >= 0.95 and r["distance_error_m"]["rms"] < 2.5, r
    assert r["setpoint_rate_hz"] >= 19.0
    # telemetry taken in at 50 Hz of simulated time: polled on the wall clock it was a few Hz of a
    # lockstep flight running several times faster than real time, and the follow lagged (distance
    # RMS 1.70 m against pymavlink's 1.37 m over the 120 s demo mission)
    gaps = np.diff(result["telemetry_times"])
    assert len(gaps) > 100 and float(np.median(gaps)) <= 0.021, np.percentile(gaps, [50, 90])


@pytest.fixture
def one_torch_thread():
    """The tracker's torch threads as `statrack fly` sets them on 2 cores (one less than the
    cores): two OpenMP threads beside the simulator process spin against it, and a lockstep
    flight, which waits on the simulator every step, slows many times over."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(default_threads())
    yield
    torch.set_num_threads(threads)


def test_spiking_tracker_drives_the_mission(tmp_path, one_torch_thread):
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
    assert (res["mode_after"].custom_mode >> 16) & 0xFF == 3, "the companion must not take control back"


def _kill(proc, **_):
    proc.kill()


@pytest.mark.realtime
def test_autopilot_link_loss_is_detected_within_2s(tmp_path):
    # real time: in lockstep a dead simulator stops the clock itself (a LockstepError)
    res = fly(tmp_path, "px4", seconds=10.0, fault=_kill, lockstep=False)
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
        super().__init__()
        self.mode, self.blind, self.clock = mode, False, None

    def update_frame(self, frame):
        if not self.blind:
            return super().update_frame(frame)
        if self.mode == "nan":
            return TrackResult((math.nan, math.nan, math.inf, 5.0), 1.0, valid=True, found=True)
        if self.mode == "stall":
            self.clock.sleep(1.5)  # 1.5 s of the mission's time on one frame
        return TrackResult((0.0, 0.0, 0.0, 0.0), 0.0, valid=False, found=False)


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


def _ground_station_session(gcs, clock, **_):
    """A ground station asks for the camera's capabilities, watches the status, then stops tracking.

    Like a real ground station it repeats an unanswered request: the first one can be lost while
    the simulator has not yet heard from the companion on its link, so it has nowhere to route it.
    Each wait polls on the mission's clock with a deadline; none is a fixed sleep.
    """
    def ask():
        gcs.conn.mav.command_long_send(1, 191, 512, 0, 259, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE(CAMERA_INFORMATION)
        return False

    def answered(kind):
        gcs.pump()
        return gcs.conn.messages.get(kind)

    ask()
    _ground_station_session.info = wait_sim(clock, lambda: answered("CAMERA_INFORMATION") or ask(), 20.0,
                                            "CAMERA_INFORMATION", step_s=0.5)
    _ground_station_session.status = wait_sim(clock, lambda: answered("CAMERA_TRACKING_IMAGE_STATUS"), 10.0,
                                              "CAMERA_TRACKING_IMAGE_STATUS")
    gcs.conn.mav.command_long_send(1, 191, 2010, 0, 0, 0, 0, 0, 0, 0, 0)  # MAV_CMD_CAMERA_STOP_TRACKING


@pytest.mark.parametrize("link_cls", ["pymavlink", "mavsdk"])
def test_ground_station_sees_the_camera_and_stops_tracking(tmp_path, link_cls):
    from companion.vehicle.mavsdk_link import MavsdkLink

    res = fly(tmp_path, "px4", seconds=25.0, fault=_ground_station_session, fault_after=3.0, ground_station=True,
              link_cls=PymavlinkLink if link_cls == "pymavlink" else MavsdkLink)
    info, status = _ground_station_session.info, _ground_station_session.status
    assert info is not None and info.flags & 1536 == 1536, "tracking point and rectangle capabilities"
    assert status is not None and status.tracking_status == 1 and 0 < status.point_x < 1
    r = res["report"]
    assert r["end_state"] == "stopped by ground station", r
    assert (res["mode_after"].custom_mode >> 24) & 0xFF == 3  # AUTO.LOITER: Hold
