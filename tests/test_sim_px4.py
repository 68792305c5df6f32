"""The PX4 personality over real UDP, flown with pymavlink: modes, arming, takeoff, offboard
entry and loss, frames, a second client taking over, landing, and shutdown."""

import math

import pytest

from tests.sim_helpers import Client, free_port, simulator

SPEED = 4.0
OFFBOARD, AUTO, LOITER, TAKEOFF, LAND = 6, 4, 3, 2, 6


def main_mode(hb):
    return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF


@pytest.fixture
def px4(tmp_path):
    port = free_port()
    with simulator("px4", f"udpout:127.0.0.1:{port}", tmp_path / "sim.log", "--speed", str(SPEED)) as proc:
        client = Client(f"udpin:127.0.0.1:{port}")
        try:
            yield client, proc, tmp_path
        finally:
            client.close()


def _airborne(client, altitude=5.0):
    client.wait_until(lambda: client.command(400, 1) == 0, timeout=10, what="arming after boot")
    assert client.command(22, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + altitude) == 0
    client.wait_until(lambda: (m := client.latest("GLOBAL_POSITION_INT")) and m.relative_alt > (altitude - 0.3) * 1000,
                      timeout=20, what="takeoff altitude")
    client.wait_until(lambda: main_mode(client.latest("HEARTBEAT")) == (AUTO, LOITER), timeout=5, what="Hold")


def test_connects_like_px4_and_streams_unasked(px4):
    client, _, _ = px4
    hb = client.wait_heartbeat()
    assert hb.autopilot == 12 and hb.type == 2 and main_mode(hb) == (AUTO, LOITER)
    client.pump(1.0)
    for kind in ("SYS_STATUS", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HOME_POSITION",
                 "EXTENDED_SYS_STATE", "GPS_RAW_INT", "BATTERY_STATUS"):
        assert client.latest(kind) is not None, kind


def test_arming_waits_for_boot_then_takeoff_then_offboard_velocity(px4):
    client, _, _ = px4
    client.wait_heartbeat()
    assert client.command(400, 1) == 1  # TEMPORARILY_REJECTED while booting (5 s simulated)
    _airborne(client)
    assert client.command(176, 1, OFFBOARD) == 1, "OFFBOARD must be refused before setpoints stream"
    client.wait_until(lambda: True, 0.3, step=lambda: client.velocity(2.0, 0.0, 0.0))
    assert client.command(176, 1, OFFBOARD) == 0
    start = client.latest("LOCAL_POSITION_NED").x
    client.wait_until(lambda: client.latest("LOCAL_POSITION_NED").x > start + 5.0, timeout=10,
                      step=lambda: client.velocity(2.0, 0.0, 0.0), what="moving north")
    assert abs(client.latest("LOCAL_POSITION_NED").vx - 2.0) < 0.3 and abs(client.latest("LOCAL_POSITION_NED").vy) < 0.1


def test_offboard_loss_falls_back_to_hold_and_body_frame_follows_heading(px4):
    client, _, _ = px4
    client.wait_heartbeat()
    _airborne(client)
    client.wait_until(lambda: True, 0.3, step=lambda: client.velocity(0, 0, 0, frame=8))
    assert client.command(176, 1, OFFBOARD) == 0
    # yaw to face east with a yaw-rate setpoint (mask 1479), then fly "forward" in the body frame
    client.wait_until(lambda: abs(client.latest("ATTITUDE").yaw - math.pi / 2) < 0.1, timeout=10,
                      step=lambda: client.velocity(0, 0, 0, frame=8, mask=1479, yaw_rate=0.5), what="yaw east")
    client.wait_until(lambda: client.latest("LOCAL_POSITION_NED").vy > 1.5, timeout=10,
                      step=lambda: client.velocity(2.0, 0, 0, frame=8), what="forward = east")
    assert abs(client.latest("LOCAL_POSITION_NED").vx) < 0.3
    # stop streaming: COM_OF_LOSS_T = 1 s later PX4 is in Hold and stops
    client.wait_until(lambda: main_mode(client.latest("HEARTBEAT")) == (AUTO, LOITER), timeout=5, what="failsafe Hold")
    client.wait_until(lambda: abs(client.latest("LOCAL_POSITION_NED").vy) < 0.2, timeout=10, what="stopping")


def test_unsupported_frame_is_ignored_and_ground_station_takes_over(tmp_path):
    api, gcs_port = free_port(), free_port()
    with simulator("px4", f"udpout:127.0.0.1:{api}", tmp_path / "sim.log", "--speed", str(SPEED),
                   "--mavlink", f"udpout:127.0.0.1:{gcs_port}"):
        client, gcs = Client(f"udpin:127.0.0.1:{api}", sysid=1), Client(f"udpin:127.0.0.1:{gcs_port}", sysid=255)
        try:
            client.wait_heartbeat()
            gcs.wait_heartbeat()
            _airborne(client)
            client.wait_until(lambda: True, 0.3, step=lambda: client.velocity(0, 0, 0))
            assert client.command(176, 1, OFFBOARD) == 0
            before = client.latest("LOCAL_POSITION_NED")
            client.wait_until(lambda: True, 1.0, step=lambda: client.velocity(3.0, 0, 0, frame=7))
            after = client.latest("LOCAL_POSITION_NED")
            assert abs(after.x - before.x) < 0.3, "PX4 ignores LOCAL_OFFSET_NED velocity setpoints"
            # A pilot on the ground-station link switches to Position mode while the companion streams
            assert gcs.command(176, 1, 3) == 0
            client.wait_until(lambda: main_mode(client.latest("HEARTBEAT"))[0] == 3, timeout=5,
                              step=lambda: client.velocity(3.0, 0, 0), what="POSCTL seen by the companion")
            client.wait_until(lambda: True, 1.0, step=lambda: client.velocity(3.0, 0, 0))
            assert main_mode(client.latest("HEARTBEAT"))[0] == 3, "setpoints must not pull it back to OFFBOARD"
        finally:
            client.close()
            gcs.close()


def test_land_disarms_and_unknown_command_is_unsupported(px4):
    client, _, _ = px4
    client.wait_heartbeat()
    _airborne(client, altitude=3.0)
    assert client.command(31000) == 3  # MAV_RESULT_UNSUPPORTED
    assert client.command(400, 0) == 2  # no disarm in the air
    assert client.command(21) == 0
    client.wait_until(lambda: not client.latest("HEARTBEAT").base_mode & 128, timeout=30, what="disarm after landing")
    assert client.latest("GLOBAL_POSITION_INT").relative_alt < 200
