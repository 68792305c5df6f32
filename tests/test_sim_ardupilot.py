"""The ArduPilot Copter personality over real TCP, flown with pymavlink: streams only on
request, boot and STABILIZE, pre-arm refusals, GUIDED, arming, takeoff, velocity frames,
GUID_TIMEOUT, the pilot's throttle in LOITER, BRAKE, RTL."""

import math
import socket
import time

import pytest

from tests.sim_helpers import Client, free_port, simulator

SPEED = 5.0
BOOT = 10.0
GUIDED, STABILIZE, RTL, LOITER, BRAKE = 4, 0, 6, 5, 17
ACCEPTED, DENIED, FAILED = 0, 2, 4


@pytest.fixture
def ardupilot(request, tmp_path):
    boot = getattr(request, "param", BOOT)
    port = free_port(socket.SOCK_STREAM)
    with simulator("ardupilot", f"tcpin:127.0.0.1:{port}", tmp_path / "sim.log", "--speed", str(SPEED),
                   "--boot-time", str(boot)):
        client = Client(f"tcp:127.0.0.1:{port}")
        try:
            yield client
        finally:
            client.close()


def request(client, msg_id, hz):
    assert client.command(511, msg_id, 1e6 / hz) == 0


def mode_is(client, mode):
    return lambda: (hb := client.latest("HEARTBEAT")) is not None and hb.custom_mode == mode


def _armed_in_guided(client):
    client.wait_heartbeat()
    for msg_id in (33, 32, 30, 1):
        request(client, msg_id, 10)
    # arming is refused in every mode until the pre-arm checks pass, and the end of the boot
    # forces STABILIZE: GUIDED before every try, and once more after arming
    client.wait_until(lambda: client.command(176, 1, GUIDED) == ACCEPTED and client.command(400, 1) == ACCEPTED,
                      timeout=15, what="armed after boot")
    assert client.command(176, 1, GUIDED) == ACCEPTED
    client.wait_until(mode_is(client, GUIDED), timeout=5, what="GUIDED")


def _airborne(client, altitude=5.0):
    _armed_in_guided(client)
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


@pytest.mark.parametrize("ardupilot", [20.0], indirect=True)  # 4 s of wall time before the checks pass
def test_arming_refused_with_prearm_text_until_ready_in_every_mode(ardupilot):
    client = ardupilot
    client.wait_heartbeat()
    request(client, 1, 10)  # SYS_STATUS
    for mode in (STABILIZE, GUIDED):
        assert client.command(176, 1, mode) == ACCEPTED, "any mode is accepted while disarmed"
        client.wait_until(mode_is(client, mode), timeout=5, what=f"mode {mode}")
        client.conn.messages.pop("STATUSTEXT", None)
        assert client.command(400, 1) == FAILED
        text = client.latest("STATUSTEXT")  # sent just before the answer
        assert text is not None and text.severity == 2 and text.text.startswith("PreArm: "), text
    prearm_bit = 1 << 28  # MAV_SYS_STATUS_PREARM_CHECK: in GUIDED it covers the GPS/EKF checks
    assert not client.latest("SYS_STATUS").onboard_control_sensors_health & prearm_bit
    assert client.command(176, 1, 99) == DENIED  # not a Copter mode
    assert client.command(22, 0, 0, 0, 0, 0, 0, 5) == FAILED, "takeoff needs an armed vehicle"
    _armed_in_guided(client)
    assert client.command(22, 0, 0, 0, 0, 0, 0, 5) == ACCEPTED
    client.wait_until(lambda: (m := client.latest("GLOBAL_POSITION_INT")) and m.relative_alt > 4500, timeout=10,
                      what="climbing to 5 m")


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
    assert client.command(176, 1, BRAKE) == 0
    client.wait_until(lambda: True, 0.5, step=lambda: client.velocity(3.0, 0, 0))
    position = client.latest("LOCAL_POSITION_NED")
    assert abs(position.vx) < 0.2, "BRAKE ignores GUIDED setpoints"
    assert abs(position.z + 4.0) < 0.3, "BRAKE holds the altitude"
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


def _sink_rate_samples(client, seconds):
    """(time_boot_ms, relative_alt mm, vz cm/s) from GLOBAL_POSITION_INT for `seconds` of wall time."""
    samples, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        msg = client.conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.2)
        if msg is not None:
            samples.append((msg.time_boot_ms, msg.relative_alt, msg.vz))
    return samples


def test_loiter_follows_the_resting_throttle_down_and_lands(ardupilot):
    """SITL's RC3 rests at 1000 us: LOITER sinks at the pilot's full descent rate (about 2.5 m/s),
    touches down, and disarms after DISARM_DELAY, as ArduCopter SITL does."""
    client = ardupilot
    _airborne(client, altitude=10.0)
    request(client, 65, 2)  # RC_CHANNELS
    client.wait_until(lambda: client.latest("RC_CHANNELS"), timeout=5, what="RC_CHANNELS")
    assert client.latest("RC_CHANNELS").chan3_raw == 1000
    client.conn.messages.pop("STATUSTEXT", None)
    assert client.command(176, 1, LOITER) == ACCEPTED
    samples = _sink_rate_samples(client, 1.0)  # 5 s simulated: the descent from 10 m is under way
    fastest = max(vz for _, _, vz in samples) / 100.0
    assert 2.3 < fastest < 2.7, f"LOITER sank at {fastest:.2f} m/s at most"
    client.wait_until(lambda: (t := client.latest("STATUSTEXT")) and t.text.startswith("SIM Hit ground at"),
                      timeout=10, what="touchdown")
    impact = float(client.latest("STATUSTEXT").text.split()[-2])
    assert 2.0 < impact < 2.7, impact
    client.wait_until(lambda: not client.latest("HEARTBEAT").base_mode & 128, timeout=10, what="auto-disarm")


def _throttle(client, pwm):
    client.conn.mav.rc_channels_override_send(1, 1, 65535, 65535, pwm, 65535, 65535, 65535, 65535, 65535,
                                              *([0] * 10))


def test_rc_override_at_mid_stick_holds_loiter_until_it_lapses(ardupilot):
    client = ardupilot
    _airborne(client, altitude=6.0)
    client.wait_until(lambda: abs(client.latest("GLOBAL_POSITION_INT").vz) < 5, timeout=10, what="climb over")
    _throttle(client, 1500)
    assert client.command(176, 1, LOITER) == ACCEPTED
    start = client.latest("GLOBAL_POSITION_INT")
    samples = []
    end = time.monotonic() + 1.0  # 5 s simulated, the override renewed well within RC_OVERRIDE_TIME (3 s)
    while time.monotonic() < end:
        _throttle(client, 1500)
        samples += _sink_rate_samples(client, 0.1)
    assert max(abs(alt - start.relative_alt) for _, alt, _ in samples) < 300, "mid-stick holds the altitude"
    # no more overrides: after RC_OVERRIDE_TIME the stick is back at rest, and the vehicle sinks
    client.wait_until(lambda: client.latest("GLOBAL_POSITION_INT").vz > 200, timeout=5, what="sinking")
