"""MAVSDK (the native `mavsdk` 4.x package) flies the simulator unchanged, like PX4/ArduPilot SITL."""

import socket
import time

import pytest

from tests.sim_helpers import free_port, simulator

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402


def wait_for(predicate, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def _system(url):
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    m.add_any_connection(url)
    system = m.first_autopilot(15.0)
    assert system is not None, "MAVSDK found no autopilot"
    return m, Telemetry(system), Action(system), Offboard(system)


@pytest.mark.slow
def test_mavsdk_flies_the_px4_personality(tmp_path):
    port = free_port()
    with simulator("px4", f"udpout:127.0.0.1:{port}", tmp_path / "sim.log", "--speed", "2"):
        m, tel, act, off = _system(f"udpin://127.0.0.1:{port}")
        try:
            wait_for(tel.health_all_ok, 15, "health ok (armable)")
            act.set_takeoff_altitude(5.0)
            act.arm()
            act.takeoff()
            wait_for(lambda: tel.position_velocity_ned().position.down_m < -4.5, 20, "takeoff to 5 m")
            off.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 0.0))
            off.start()
            wait_for(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 5, "OFFBOARD")
            wait_for(lambda: tel.position_velocity_ned().position.north_m > 5.0, 15, "flying north")
            assert abs(tel.position_velocity_ned().velocity.north_m_s - 2.0) < 0.3
            off.stop()
            wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, 5, "Hold after offboard.stop()")
            act.land()
            wait_for(lambda: not tel.armed(), 40, "landed and disarmed")
        finally:
            m.destroy()


@pytest.mark.slow
def test_mavsdk_flies_the_ardupilot_personality(tmp_path):
    port = free_port(socket.SOCK_STREAM)
    with simulator("ardupilot", f"tcpin:127.0.0.1:{port}", tmp_path / "sim.log", "--speed", "2", "--boot-time", "6"):
        m, tel, act, off = _system(f"tcpout://127.0.0.1:{port}")
        try:
            # ArduPilot streams nothing until asked; MAVSDK's set_rate_* asks with SET_MESSAGE_INTERVAL
            tel.set_rate_position_velocity_ned(10.0)
            act.set_takeoff_altitude(4.0)
            # arming is refused in every mode until the GPS/EKF pre-arm checks pass, as on ArduPilot SITL
            # (MAVSDK's is_armable, the pre-arm bit of STABILIZE, turns true earlier): retried until then
            wait_for(lambda: _try(act.arm), 20, "arming once the pre-arm checks pass")
            # MAVSDK switches to GUIDED (accepted: armed and ready), then MAV_CMD_NAV_TAKEOFF
            wait_for(lambda: _try(act.takeoff), 20, "takeoff in GUIDED")
            wait_for(lambda: tel.position_velocity_ned().position.down_m < -3.6, 20, "takeoff to 4 m")
            # only at altitude: a GUIDED setpoint cancels a takeoff still climbing
            off.set_velocity_body(VelocityBodyYawspeed(1.5, 0.0, 0.0, 0.0))
            off.start()
            wait_for(lambda: tel.position_velocity_ned().position.north_m > 3.0, 15, "flying north in GUIDED")
        finally:
            m.destroy()


def _try(call) -> bool:
    try:
        call()
        return True
    except Exception:  # MAVSDK raises ActionError while the autopilot refuses
        return False
