"""The ArduPilot Copter personality over real TCP, flown with pymavlink: streams only on
request, boot and STABILIZE, GUIDED, arming, takeoff, velocity frames, GUID_TIMEOUT, RTL."""

import math
import socket
import time

import pytest

from tests.sim_helpers import Client, free_port, simulator

SPEED = 5.0
BOOT = 10.0
GUIDED, STABILIZE, RTL, LOITER = 4, 0, 6, 5


@pytest.fixture
def ardupilot(tmp_path):
    port = free_port(socket.SOCK_STREAM)
    with simulator("ardupilot", f"tcpin:127.0.0.1:{port}", tmp_path / "sim.log", "--speed", str(SPEED),
                   "--boot-time", str(BOOT)):
        client = Client(f"tcp:127.0.0.1:{port}")
        try:
            yield client
        finally:
            client.close()


def request(client, msg_id, hz):
    assert client.command(511, msg_id, 1e6 / hz) == 0


def _ready_in_guided(client):
    client.wait_heartbeat()
    for msg_id in (33, 32, 30, 1):
        request(client, msg_id, 10)
    # boot completes after BOOT s and forces STABILIZE; GUIDED needs a position until then
    client.wait_until(lambda: client.command(176, 1, GUIDED) == 0, timeout=15, what="GUIDED after boot")
    client.wait_until(lambda: client.latest("HEARTBEAT").custom_mode == GUIDED, timeout=5, what="GUIDED")


def _airborne(client, altitude=5.0):
    _ready_in_guided(client)
    assert client.command(400, 1) == 0
    assert client.command(22, 0, 0, 0, 0, 0, 0, altitude) == 0
    client.wait_until(lambda: (m := client.latest("GLOBAL_POSITION_INT")) and m.relative_alt > (altitude - 0.3) * 1000,
                      timeout=20, what="takeoff altitude")


def test_only_heartbeat_until_asked_and_requested_rates(ardupilot):
    client = ardupilot
    hb = client.wait_heartbeat()
    assert hb.autopilot == 3 and hb.custom_mode == STABILIZE
    client.pump(1.0)
    assert client.latest("LOCAL_POSITION_NED") is None and client.latest("ATTITUDE") is None
    request(client, 32, 10)
    client.conn.mav.request_data_stream_send(1, 1, 10, 4, 1)  # EXTRA1 (ATTITUDE) at 4 Hz
    client.pump(0.1)
    seen = {"LOCAL_POSITION_NED": 0, "ATTITUDE": 0}
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        msg = client.conn.recv_match(blocking=True, timeout=0.2)
        if msg is not None and msg.get_type() in seen:
            seen[msg.get_type()] += 1
    # 2 s of wall time = 10 s simulated: about 100 at 10 Hz and 40 at 4 Hz
    assert 70 <= seen["LOCAL_POSITION_NED"] <= 130 and 25 <= seen["ATTITUDE"] <= 55, seen


def test_guided_refused_before_boot_and_arming_rules(ardupilot):
    client = ardupilot
    client.wait_heartbeat()
    assert client.command(176, 1, GUIDED) == 4  # MAV_RESULT_FAILED: requires position
    assert client.command(176, 1, 99) == 2  # not a Copter mode
    _ready_in_guided(client)
    assert client.command(22, 0, 0, 0, 0, 0, 0, 5) == 4, "takeoff needs an armed vehicle"
    assert client.command(400, 1) == 0


def test_takeoff_then_body_velocity_then_guid_timeout_stops(ardupilot):
    client = ardupilot
    _airborne(client)
    client.wait_until(lambda: client.latest("LOCAL_POSITION_NED").vx > 1.8, timeout=10,
                      step=lambda: client.velocity(2.0, 0.0, 0.0, frame=9), what="BODY_OFFSET_NED velocity")
    # no more setpoints: GUID_TIMEOUT = 3 s simulated, then the vehicle stops and holds
    client.wait_until(lambda: abs(client.latest("LOCAL_POSITION_NED").vx) < 0.1, timeout=5, what="stop after timeout")
    assert client.latest("HEARTBEAT").custom_mode == GUIDED


def test_setpoints_ignored_outside_guided_and_rtl_lands(ardupilot):
    client = ardupilot
    _airborne(client, altitude=4.0)
    assert client.command(176, 1, LOITER) == 0
    client.wait_until(lambda: True, 0.5, step=lambda: client.velocity(3.0, 0, 0))
    assert abs(client.latest("LOCAL_POSITION_NED").vx) < 0.2, "LOITER ignores GUIDED setpoints"
    client.conn.mav.set_mode_send(1, 1, RTL)  # SET_MODE message, as pymavlink's set_mode does
    client.wait_until(lambda: client.latest("HEARTBEAT").custom_mode == RTL, timeout=5, what="RTL")
    client.wait_until(lambda: not client.latest("HEARTBEAT").base_mode & 128, timeout=40, what="landed and disarmed")


def test_reconnecting_client_is_served_again(ardupilot):
    client = ardupilot
    client.wait_heartbeat()
    port = int(client.conn.destination_addr[1]) if hasattr(client.conn, "destination_addr") else None
    client.close()
    assert port is not None
    again = Client(f"tcp:127.0.0.1:{port}")
    try:
        again.wait_heartbeat(timeout=10)
    finally:
        again.close()
    client.conn = again.conn  # the fixture closes it


def test_set_message_interval_disable_and_param_protocol(ardupilot):
    client = ardupilot
    client.wait_heartbeat()
    request(client, 32, 10)
    client.pump(0.5)
    assert client.command(511, 32, -1) == 0
    client.pump(0.3)
    client.conn.messages.pop("LOCAL_POSITION_NED", None)
    client.pump(1.0)
    assert client.latest("LOCAL_POSITION_NED") is None
    client.conn.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 1.5, 9)
    value = client.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
    assert value is not None and value.param_id == "GUID_TIMEOUT" and math.isclose(value.param_value, 1.5)
