"""ArduCopter's boot, stepped in-process: arming is refused in every mode until the pre-arm
checks pass, with a "PreArm: ..." text on each refusal and every 30 s while not ready; modes
are accepted while disarmed; the boot's end forces STABILIZE exactly once, and a GUIDED request
accepted at the instant the position becomes ready stays GUIDED (the order of a request and
the simulator's watchdog tick in the same step must not matter)."""

from sim_bridge.autopilot import ArduCopter
from sim_bridge.physics import Multicopter

ACCEPTED, FAILED = 0, 4
CRITICAL = 2


def test_guided_accepted_at_readiness_survives_the_next_watchdog_tick():
    ap = ArduCopter(Multicopter(), boot_time_s=10.0)
    assert ap.set_mode_from_custom(ArduCopter.GUIDED, 9.9) == ACCEPTED  # disarmed: no position needed
    ap.watchdog(10.0)
    assert ap.mode == ArduCopter.STABILIZE, "the end of the boot forces STABILIZE"
    assert ap.set_mode_from_custom(ArduCopter.GUIDED, 10.0) == ACCEPTED
    ap.watchdog(10.0)
    ap.watchdog(10.1)
    assert ap.mode == ArduCopter.GUIDED
    assert ap.events.count("boot complete: mode STABILIZE") == 1


def test_guided_requested_at_the_instant_of_readiness_is_kept():
    ap = ArduCopter(Multicopter(), boot_time_s=10.0)
    assert ap.set_mode_from_custom(ArduCopter.GUIDED, 10.0) == ACCEPTED  # before the watchdog's tick
    ap.watchdog(10.0)
    assert ap.mode == ArduCopter.GUIDED


def test_boot_completion_still_forces_stabilize_when_nothing_was_asked():
    ap = ArduCopter(Multicopter(), boot_time_s=10.0)
    assert ap.set_mode_from_custom(ArduCopter.ALT_HOLD, 5.0) == ACCEPTED
    ap.watchdog(9.0)
    assert ap.mode == ArduCopter.ALT_HOLD
    ap.watchdog(10.0)
    assert ap.mode == ArduCopter.STABILIZE and "boot complete: mode STABILIZE" in ap.events


def test_arming_refused_in_every_mode_until_ready_with_the_reason():
    ap = ArduCopter(Multicopter(), boot_time_s=40.0)
    for now in (1.0, 15.0, 30.0, 39.9):
        for mode in (ArduCopter.STABILIZE, ArduCopter.ALT_HOLD, ArduCopter.GUIDED, ArduCopter.LOITER):
            assert ap.set_mode_from_custom(mode, now) == ACCEPTED
            ap.texts.clear()
            assert ap.arm_request(now) == FAILED, (now, mode)
            assert len(ap.texts) == 1 and ap.texts[0][0] == CRITICAL and ap.texts[0][1].startswith("PreArm: ")
    assert not ap.armed
    ap.watchdog(40.0)  # the boot ends: STABILIZE
    assert ap.arm_request(40.0) == ACCEPTED and ap.armed


def test_prearm_reasons_follow_the_boot():
    ap = ArduCopter(Multicopter(), boot_time_s=40.0)
    reasons = [ap.prearm_failure(t) for t in (1.0, 15.0, 25.0, 40.0)]
    assert reasons[0] == "PreArm: GPS 1: Bad fix"  # no 3D fix yet (GPS_RAW_INT says so too)
    assert reasons[1] != reasons[0] and reasons[2] != reasons[1] and reasons[3] is None


def test_not_armable_mode_is_refused_after_ready():
    ap = ArduCopter(Multicopter(), boot_time_s=5.0)
    ap.watchdog(5.0)
    assert ap.set_mode_from_custom(ArduCopter.BRAKE, 6.0) == ACCEPTED
    ap.texts.clear()
    assert ap.arm_request(6.0) == FAILED and ap.texts == [(CRITICAL, "Arm: Mode not armable")]


def test_prearm_failure_repeated_every_30_s_while_disarmed_and_not_ready():
    ap = ArduCopter(Multicopter(), boot_time_s=70.0)
    said = []
    for step in range(0, 9000):  # 90 s at 100 Hz
        now = step / 100.0
        ap.watchdog(now)
        said += [(now, text) for _, text in ap.texts]
        ap.texts.clear()
    times = [t for t, text in said if text.startswith("PreArm: ")]
    assert times == [4.0, 34.0, 64.0], said  # first soon after start-up, then every 30 s, none once ready
