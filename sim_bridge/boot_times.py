"""How long each simulated autopilot takes from start until it can be armed, in simulated
seconds: PX4 SITL is ready in a few seconds, ArduPilot SITL waits for its EKF to converge.
A module of its own, without pymavlink, so the CLI can state the defaults in its help and
`statrack fly --sim` can time the target's start by them without loading the autopilot."""

from __future__ import annotations

BOOT_TIME_S = {"px4": 5.0, "ardupilot": 40.0}


def describe() -> str:
    """The defaults as the CLI's help states them, e.g. 'px4 5 s, ardupilot 40 s'."""
    return ", ".join(f"{name} {seconds:g} s" for name, seconds in BOOT_TIME_S.items())
