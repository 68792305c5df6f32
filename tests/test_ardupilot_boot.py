"""ArduCopter's boot completion forces STABILIZE exactly once, and a GUIDED request accepted at
the instant the position becomes ready stays GUIDED (the order of a request and the
simulator's watchdog tick in the same step must not matter)."""

from sim_bridge.autopilot import ArduCopter
from sim_bridge.physics import Multicopter

ACCEPTED, FAILED = 0, 4


def test_guided_accepted_at_readiness_survives_the_next_watchdog_tick():
    ap = ArduCopter(Multicopter(), boot_time_s=10.0)
    assert ap.set_mode_from_custom(ArduCopter.GUIDED, 9.9) == FAILED  # "requires position"
    assert ap.set_mode_from_custom(ArduCopter.GUIDED, 10.0) == ACCEPTED
    ap.watchdog(10.0)
    ap.watchdog(10.1)
    assert ap.mode == ArduCopter.GUIDED
    assert ap.events.count("boot complete: mode STABILIZE") == 1


def test_boot_completion_still_forces_stabilize_when_nothing_was_asked():
    ap = ArduCopter(Multicopter(), boot_time_s=10.0)
    assert ap.set_mode_from_custom(ArduCopter.ALT_HOLD, 5.0) == ACCEPTED  # not a position mode
    ap.watchdog(9.0)
    assert ap.mode == ArduCopter.ALT_HOLD
    ap.watchdog(10.0)
    assert ap.mode == ArduCopter.STABILIZE and "boot complete: mode STABILIZE" in ap.events
