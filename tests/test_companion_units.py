"""Companion building blocks on synthetic inputs: geometry, filters, controller, safety rules."""

import math

import numpy as np
import pytest

from companion.control import FollowConfig, FollowController, VelocitySetpoint
from companion.filter import BoxFilter, FilterConfig, GroundFilter
from companion.geometry import CameraModel
from companion.safety import (CONTINUE, HOLD, LAND, RELEASE, RESUME, RETURN, SafetyConfig, SafetyGovernor,
                             SafetyInputs)


def test_ground_point_of_the_image_centre():
    cam = CameraModel(640, 480, 80.0, mount_pitch_deg=-45.0)
    # 15 m up, looking north 45 degrees down: the centre pixel hits the ground 15 m north
    p = cam.ground_point(320, 240, np.array([0.0, 0.0, -15.0]), 0, 0, 0.0)
    assert np.allclose(p, (15.0, 0.0), atol=1e-6)
    p = cam.ground_point(320, 240, np.array([0.0, 0.0, -15.0]), 0, 0, math.pi / 2)
    assert np.allclose(p, (0.0, 15.0), atol=1e-6)
    assert cam.ground_point(320, 0, np.array([0.0, 0.0, -15.0]), 0, 0, 0.0) is not None
    level = CameraModel(640, 480, 80.0, mount_pitch_deg=0.0)
    assert level.ground_point(320, 100, np.array([0.0, 0.0, -15.0]), 0, 0, 0) is None  # above the horizon


def test_box_filter_gates_and_coasts():
    f = BoxFilter(FilterConfig(min_score=0.5))
    assert f.update((100, 100, 20, 20), 0.9, 0.0)
    for k in range(1, 11):
        assert f.update((100 + 5 * k, 100, 20, 20), 0.9, 0.1 * k)
    assert not f.update((400, 300, 20, 20), 0.9, 1.1), "a jump far outside the gate is rejected"
    assert not f.update((155, 100, 20, 20), 0.2, 1.1), "low scores are rejected"
    x, y, w, h = f.box_at(1.3)  # coasting on the velocity estimate (~50 px/s)
    assert 160 < x < 175 and abs(w - 20) < 2


def test_ground_filter_estimates_velocity_and_rejects_nan():
    g = GroundFilter()
    for k in range(30):
        t = 0.1 * k
        assert g.update(np.array([10 + 3 * t, -2 * t]), t)
    est = g.state_at(3.0)
    assert abs(est[2] - 3.0) < 0.3 and abs(est[3] + 2.0) < 0.3
    assert not g.update(np.array([math.nan, 0.0]), 3.1)


def test_controller_holds_standoff_and_height_and_faces_the_target():
    ctl = FollowController(FollowConfig(standoff_m=10, height_m=12, max_speed=5, max_accel=100))
    pos, yaw = np.array([0.0, 0.0, -12.0]), 0.0
    sp = ctl.update(0.05, pos, yaw, np.array([10.0, 0.0]), np.zeros(2))
    assert abs(sp.north) < 1e-6 and abs(sp.down) < 1e-6 and abs(sp.yaw_rate) < 1e-6  # already in place
    sp = ctl.update(0.05, pos, yaw, np.array([30.0, 0.0]), np.array([2.0, 0.0]))
    assert sp.north == pytest.approx(5.0)  # clamped to max_speed
    sp = ctl.update(0.05, pos, math.pi / 2, np.array([20.0, 0.0]), np.zeros(2))
    assert sp.yaw_rate < 0  # turn left to face north
    slow = FollowController(FollowConfig(max_accel=2.0))
    step = slow.update(0.05, pos, 0.0, np.array([40.0, 0.0]), np.zeros(2))
    assert math.hypot(step.north, step.east) <= 2.0 * 0.05 + 1e-9  # acceleration-limited


def _inputs(now, **kw):
    base = dict(setpoint=VelocitySetpoint(1.0, 0.0, 0.0, 0.1), pipeline_time=now, target_time=now,
                vehicle_ned=np.array([0.0, 0.0, -15.0]), follow_mode_active=True, last_heartbeat=now)
    base.update(kw)
    return SafetyInputs(now, **base)


def test_stale_pipeline_gives_zero_velocity_within_ttl():
    gov = SafetyGovernor(SafetyConfig(setpoint_ttl_s=0.5))
    out, action = gov.decide(_inputs(10.0, pipeline_time=9.6, target_time=9.6))
    assert out.north == 1.0 and action == CONTINUE
    out, _ = gov.decide(_inputs(10.0, pipeline_time=9.4, target_time=9.4))
    assert (out.north, out.east, out.down, out.yaw_rate) == (0, 0, 0, 0)
    assert gov.events[-1].kind == "stale"


def test_lost_target_ladder_coast_stop_hold_return():
    gov = SafetyGovernor(SafetyConfig(coast_s=1, stop_s=3, hold_s=6, lost_action="return"))
    seen = 100.0
    out, action = gov.decide(_inputs(100.5, target_time=seen))
    assert out.north == 1.0 and action == CONTINUE  # coasting on the prediction
    out, action = gov.decide(_inputs(102.0, target_time=seen))
    assert out.north == 0.0 and action == CONTINUE  # stopped
    _, action = gov.decide(_inputs(103.5, target_time=seen))
    assert action == HOLD
    gov.commanded_exit = True
    assert gov.decide(_inputs(104.0, target_time=seen, follow_mode_active=False)) == (None, HOLD)
    assert gov.decide(_inputs(106.5, target_time=seen, follow_mode_active=False)) == (None, RETURN)
    gov2 = SafetyGovernor(SafetyConfig(coast_s=1, stop_s=3, hold_s=6))
    gov2.commanded_exit = True
    assert gov2.decide(_inputs(50.0, target_time=49.9, follow_mode_active=False))[1] == RESUME


def test_a_pilot_who_takes_over_during_the_companions_hold_keeps_the_vehicle():
    gov = SafetyGovernor(SafetyConfig(coast_s=1, stop_s=3, hold_s=12))
    gov.decide(_inputs(10.0, target_time=10.0))
    assert gov.decide(_inputs(13.5, target_time=10.0))[1] == HOLD
    gov.held(13.5)
    # a heartbeat from before the hold still shows the follow mode; one from after it shows Hold: ours
    assert gov.decide(_inputs(13.6, target_time=10.0, companion_mode_active=True, mode_time=13.55)) == (None, HOLD)
    # then the pilot's POSCTL: released, and the target's return does not take the vehicle back
    assert gov.decide(_inputs(15.0, target_time=10.0, companion_mode_active=False, mode_time=14.9)) == (None, RELEASE)
    assert gov.decide(_inputs(15.5, target_time=15.4, pipeline_time=15.4, companion_mode_active=True)) == \
        (None, RELEASE)
    assert [e.kind for e in gov.events][-1] == "takeover"


def test_a_low_battery_ends_the_follow_with_the_configured_action():
    gov = SafetyGovernor(SafetyConfig(low_battery_pct=25.0, low_battery_action="land"))
    assert gov.decide(_inputs(1.0, battery_pct=30.0))[1] == CONTINUE
    assert gov.decide(_inputs(1.1, battery_pct=None))[1] == CONTINUE  # not reported: nothing to go by
    assert gov.decide(_inputs(1.2, battery_pct=24.0)) == (None, LAND)
    assert gov.events[-1].kind == "low_battery" and gov.escalated == LAND
    off = SafetyGovernor(SafetyConfig(low_battery_pct=0.0))
    assert off.decide(_inputs(1.0, battery_pct=3.0))[1] == CONTINUE
    with pytest.raises(ValueError, match="low_battery_action"):
        SafetyConfig(low_battery_action="hold")


def test_takeover_releases_for_good_and_link_loss_sends_nothing():
    gov = SafetyGovernor()
    assert gov.decide(_inputs(1.0, follow_mode_active=False)) == (None, RELEASE)
    assert gov.decide(_inputs(2.0, follow_mode_active=True)) == (None, RELEASE), "never re-take control"
    gov = SafetyGovernor(SafetyConfig(link_timeout_s=2.0))
    assert gov.decide(_inputs(10.0, last_heartbeat=7.5))[0] is None
    assert [e.kind for e in gov.events] == ["link_lost"]


def test_non_finite_and_geofence_and_clamps():
    gov = SafetyGovernor(SafetyConfig(max_speed=5, geofence_radius_m=100, max_yaw_rate_deg=30))
    out, _ = gov.decide(_inputs(1.0, setpoint=VelocitySetpoint(math.nan, 0, 0, 0)))
    assert out == VelocitySetpoint.zero()
    out, _ = gov.decide(_inputs(1.0, setpoint=VelocitySetpoint(30.0, 40.0, 0, 3.0)))
    assert math.hypot(out.north, out.east) == pytest.approx(5.0) and out.yaw_rate == pytest.approx(math.radians(30))
    out, action = gov.decide(_inputs(1.0, vehicle_ned=np.array([90.0, 60.0, -15.0])))
    assert action == RETURN and out == VelocitySetpoint.zero() and gov.events[-1].kind == "geofence"
    with pytest.raises(ValueError):
        SafetyConfig(setpoint_ttl_s=3.0)


def test_pose_history_interpolates_to_the_capture_time():
    from companion.vehicle.base import PoseHistory, VehicleState, state_at

    h = PoseHistory()
    h.add(1.0, 0.0, 0.0, math.radians(170), np.array([0.0, 0.0, -10.0]))
    h.add(2.0, 0.2, 0.0, math.radians(-170), np.array([2.0, 0.0, -10.0]))
    roll, _, yaw, pos = h.at(1.5)
    assert roll == pytest.approx(0.1) and abs(abs(yaw) - math.pi) < 1e-9  # through 180 deg, not through 0
    assert np.allclose(pos, (1.0, 0.0, -10.0))
    st = state_at(VehicleState(), h, 5.0)
    assert st.roll == pytest.approx(0.2) and st.position_ned[0] == pytest.approx(2.0)


def test_after_a_link_loss_nothing_is_sent_until_a_fresh_heartbeat_tells_the_mode():
    """Telemetry can come back before the next heartbeat: the mode the companion knows is then from
    before the loss (the autopilot has most likely failed safe meanwhile), so it sends nothing
    until a heartbeat after the loss says the mode."""
    import numpy as np

    from companion.control import VelocitySetpoint
    from companion.safety import RELEASE, SafetyGovernor, SafetyInputs

    gov = SafetyGovernor()
    sp = VelocitySetpoint(1.0, 0.0, 0.0, 0.0)

    def decide(now, heard, mode_time, follow=True):
        return gov.decide(SafetyInputs(now, sp, now, now, np.zeros(3), follow, heard, mode_time))

    assert decide(1.0, 1.0, 1.0)[0] is not None
    assert decide(4.0, 1.0, 1.0)[0] is None and gov.link_lost  # nothing heard for 3 s
    out, _ = decide(9.0, 9.0, 1.0)  # telemetry back, the mode still the one from before
    assert out is None and gov.link_lost
    out, action = decide(9.5, 9.5, 9.4, follow=False)  # a fresh heartbeat: the autopilot is in Hold
    assert out is None and action == RELEASE and not gov.link_lost
