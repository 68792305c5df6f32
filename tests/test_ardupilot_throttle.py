"""ArduCopter's pilot throttle, stepped in-process: the stick is a climb rate in LOITER (and
ALT_HOLD, POSHOLD) with a deadzone around mid-stick; at rest (SITL's RC3 = 1000 us) the vehicle
sinks at the full pilot descent rate and lands; an RC override lapses after RC_OVERRIDE_TIME;
BRAKE holds position and altitude whatever the stick says."""

import numpy as np
import pytest

from sim_bridge.autopilot import ArduCopter, Setpoint
from sim_bridge.physics import Multicopter, VehicleLimits

DT = 0.01


class Stepper:
    def __init__(self, boot=1.0):
        self.sim = Multicopter(VehicleLimits(max_descent_speed=5.0))  # as the simulator builds it
        self.ap = ArduCopter(self.sim, boot_time_s=boot)
        self.steps = 0

    @property
    def now(self):
        return self.steps * DT

    def run(self, seconds, until=None):
        for _ in range(int(round(seconds / DT))):
            self.ap.watchdog(self.now)
            self.sim.step(DT, self.ap.command(self.now), self.ap.armed)
            self.ap.after_step(self.now)
            self.steps += 1
            if until is not None and until():
                return True
        return False

    def airborne(self, altitude):
        self.run(1.0)
        assert self.ap.set_mode_from_custom(ArduCopter.GUIDED, self.now) == 0
        assert self.ap.arm_request(self.now) == 0
        assert self.ap.takeoff(altitude, self.now) == 0
        assert self.run(30.0, until=lambda: self.ap.behaviour == "hold")
        self.run(3.0)


@pytest.mark.parametrize("pwm, rate", [(1000, -2.5), (1200, -1.25), (1450, 0.0), (1500, 0.0), (1550, 0.0),
                                       (1800, 1.25), (2000, 2.5)])
def test_climb_rate_follows_the_stick(pwm, rate):
    ap = ArduCopter(Multicopter())
    ap.rc_override(pwm, 0.0)
    assert ap.pilot_climb_rate(0.0) == pytest.approx(rate)


def test_rc_override_lapses_back_to_the_resting_stick():
    ap = ArduCopter(Multicopter())
    assert ap.throttle_us(0.0) == 1000
    ap.rc_override(1500, 10.0)
    assert ap.throttle_us(12.9) == 1500 and ap.throttle_us(13.1) == 1000
    ap.rc_override(1600, 20.0)
    ap.rc_override(None, 20.5)  # released
    assert ap.throttle_us(20.6) == 1000


def test_loiter_at_rest_sinks_at_the_pilot_rate_lands_and_disarms():
    s = Stepper()
    s.airborne(10.0)
    assert s.ap.set_mode_from_custom(ArduCopter.LOITER, s.now) == 0
    start, fastest = s.now, 0.0
    while s.sim.state.position_ned[2] < 0.0 and s.now - start < 20.0:
        s.run(DT)
        fastest = max(fastest, float(s.sim.state.velocity_ned[2]))
    assert fastest == pytest.approx(2.5, abs=0.05)
    assert 4.0 < s.now - start < 6.0  # 10 m at 2.5 m/s, plus the time to get there
    assert s.ap.armed
    assert s.run(12.0, until=lambda: not s.ap.armed), "auto-disarm after DISARM_DELAY on the ground"


def test_brake_holds_position_and_altitude_with_the_stick_at_rest():
    s = Stepper()
    s.airborne(8.0)
    assert s.ap.set_mode_from_custom(ArduCopter.BRAKE, s.now) == 0
    held = s.sim.state.position_ned.copy()
    worst = 0.0
    for _ in range(20):
        s.run(1.0)
        worst = max(worst, float(abs(s.sim.state.position_ned - held).max()))
    assert worst < 0.05 and s.ap.armed


def test_guided_descent_keeps_the_autopilot_limit():
    """The airframe may sink faster than WPNAV_SPEED_DN only under the pilot's stick."""
    s = Stepper()
    s.airborne(10.0)
    ap = s.ap
    ap.on_setpoint(Setpoint(s.now, 1, None, np.array([0.0, 0.0, 4.0]), None, 0.0, s.sim.state.position_ned.copy(),
                            0.0), s.now)
    s.run(2.5)  # within GUID_TIMEOUT
    assert s.sim.state.velocity_ned[2] == pytest.approx(1.5, abs=0.03)
