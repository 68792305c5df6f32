"""The companion's two autopilot links (pymavlink, MAVSDK) against the ArduPilot personality,
which behaves as ArduCopter SITL does: arming is refused in every mode until the GPS/EKF pre-arm
checks pass, and the end of the boot forces STABILIZE. A link started at the same moment as
the simulator waits, arms in GUIDED and takes off; and its hold keeps the altitude, where
LOITER would sink with the resting throttle stick.

A second simulator link serves a plain pymavlink observer, whose GLOBAL_POSITION_INT carries
the simulator's own clock, so hold drift is measured over simulated seconds."""

import logging
import re
import socket
import time

import pytest

from tests.sim_helpers import Client, free_port, simulator

SPEED = 4.0
BOOT = 12.0  # simulated seconds: 3 s of wall time at SPEED
ALTITUDE = 5.0
GUIDED, BRAKE = 4, 17
LINKS = ["pymavlink", pytest.param("mavsdk", marks=pytest.mark.slow)]


def make_link(kind: str, url: str):
    if kind == "pymavlink":
        from companion.vehicle.pymavlink_link import PymavlinkLink

        return PymavlinkLink(url, "ardupilot")
    pytest.importorskip("mavsdk")
    from companion.vehicle.mavsdk_link import MavsdkLink

    return MavsdkLink(url, "ardupilot")


class Flight:
    def __init__(self, link, observer: Client, log_path):
        self.link, self.observer, self.log_path = link, observer, log_path

    def position(self):
        """The newest GLOBAL_POSITION_INT: (simulated seconds, metres above home)."""
        msg = self.observer.latest("GLOBAL_POSITION_INT")
        return (msg.time_boot_ms / 1000.0, msg.relative_alt / 1000.0) if msg is not None else None

    def wait_altitude(self, metres: float) -> None:
        self.observer.wait_until(lambda: (p := self.position()) and p[1] > metres, timeout=10,
                                 what=f"{metres:.1f} m seen by the observer")

    def sim_events(self, pattern: str) -> list[float]:
        """Simulated times of the simulator's logged events that match `pattern`."""
        return [float(m.group(1)) for m in re.finditer(r"t=([0-9.]+) " + pattern, self.log_path.read_text())]


@pytest.fixture
def flight(request, tmp_path):
    port, observer_port = free_port(socket.SOCK_STREAM), free_port(socket.SOCK_STREAM)
    log_path = tmp_path / "sim.log"
    with simulator("ardupilot", f"tcpin:127.0.0.1:{port}", log_path, "--speed", str(SPEED), "--boot-time", str(BOOT),
                   "--mavlink", f"tcpin:127.0.0.1:{observer_port}"):
        link = make_link(request.param, f"tcp:127.0.0.1:{port}")  # at once: the autopilot is still booting
        observer = Client(f"tcp:127.0.0.1:{observer_port}")
        try:
            observer.wait_heartbeat()
            assert observer.command(511, 33, 1e5) == 0  # GLOBAL_POSITION_INT at 10 Hz
            yield Flight(link, observer, log_path)
        finally:
            observer.close()
            link.close()


@pytest.mark.parametrize("flight", LINKS, indirect=True)
def test_link_started_with_the_simulator_waits_and_takes_off_in_guided(flight):
    link = flight.link
    link.connect(timeout=20)
    link.wait_ready(timeout=30)
    link.arm_and_takeoff(ALTITUDE, timeout=30)
    flight.wait_altitude(ALTITUDE - 0.5)
    armed = flight.sim_events("armed")
    assert len(armed) == 1 and armed[0] >= BOOT, f"armed at {armed}, before the pre-arm checks passed"
    assert flight.sim_events("PreArm: "), "the autopilot said why it was not ready"
    assert flight.observer.latest("HEARTBEAT").custom_mode == GUIDED


@pytest.mark.parametrize("flight", LINKS, indirect=True)
def test_arming_is_retried_with_the_prearm_reason_logged(flight, caplog):
    link = flight.link
    link.connect(timeout=20)
    with caplog.at_level(logging.INFO, logger="companion.vehicle.base"):
        link.arm_and_takeoff(ALTITUDE, timeout=30, arm_timeout=30)  # no wait_ready: the first tries fail
    refusals = [r.getMessage() for r in caplog.records if r.getMessage().startswith("arming refused")]
    assert refusals and all("PreArm: " in m for m in refusals), refusals
    assert flight.sim_events("armed")[0] >= BOOT
    flight.wait_altitude(ALTITUDE - 0.5)


@pytest.mark.parametrize("flight", LINKS, indirect=True)
def test_hold_keeps_the_altitude(flight):
    link = flight.link
    link.connect(timeout=20)
    link.wait_ready(timeout=30)
    link.arm_and_takeoff(ALTITUDE, timeout=30)
    observer = flight.observer
    # settle at the takeoff altitude (the takeoff ends 0.1 m short and then holds)
    observer.wait_until(lambda: abs(observer.latest("GLOBAL_POSITION_INT").vz) < 5, timeout=10, what="climb over")
    link.hold()
    t0, alt0 = flight.position()
    samples = []
    deadline = time.monotonic() + 3 * 12.0 / SPEED + 5.0
    while time.monotonic() < deadline:
        t, alt = flight.position()
        samples.append((t, alt))
        if t >= t0 + 12.0:
            break
        observer.pump(0.05)
    else:
        raise AssertionError("12 s of simulated time did not pass")
    drift = max(abs(alt - alt0) for _, alt in samples)
    assert drift < 0.5, f"altitude moved {drift:.2f} m in {samples[-1][0] - t0:.1f} s of hold"
    assert abs(alt0 - ALTITUDE) < 0.5
    assert observer.latest("HEARTBEAT").custom_mode == BRAKE  # LOITER would follow the resting stick down
    assert link.companion_mode_active(), f"the link's own hold ({link.snapshot().mode}) taken for a takeover"
