"""Malformed or unexpected MAVLink never stops the simulator."""

import math
import os
import time

from tests.sim_helpers import Client, free_port, simulator


def test_garbage_truncated_and_absurd_messages_are_survived(tmp_path):
    port = free_port()
    log = tmp_path / "sim.log"
    with simulator("px4", f"udpin:127.0.0.1:{port}", log, "--speed", "4") as proc:
        client = Client(f"udpout:127.0.0.1:{port}")
        try:
            # a udpin autopilot answers whoever spoke last: keep announcing ourselves until it does
            client.wait_until(lambda: client.latest("HEARTBEAT"), timeout=20,
                              step=lambda: client.conn.mav.heartbeat_send(6, 8, 0, 0, 0), what="first heartbeat")
            rng = os.urandom
            client.conn.write(rng(300))  # noise
            client.conn.write(bytes([0xFD, 30, 0, 0, 0, 255, 190, 76, 0, 0]))  # MAVLink 2 header cut short
            client.conn.write(bytes([0xFE, 255]) + rng(40))  # MAVLink 1 with a wrong length
            packet = bytearray(client.conn.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(client.conn.mav))
            packet[-1] ^= 0xFF  # bad CRC
            client.conn.write(bytes(packet))
            # values a broken client might send
            client.conn.mav.command_long_send(1, 1, 176, 0, math.nan, math.inf, -math.inf, 0, 0, 0, 0)
            client.conn.mav.command_long_send(1, 1, 511, 0, 9999, -5, 0, 0, 0, 0, 0)
            client.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, 3527, 0, 0, 0, math.nan, math.inf, 0,
                                                               0, 0, 0, 0, 0)
            client.conn.mav.set_position_target_local_ned_send(0, 1, 1, 42, 0, 1e30, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
            client.conn.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)
            client.conn.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", math.nan, 9)
            for _ in range(50):
                client.conn.write(rng(int.from_bytes(rng(1), "little") + 1))
            # a random chunk may open a bogus frame of up to 280 bytes that swallows what follows, as on a real
            # serial link; zero bytes (no start marker) complete it and the parser resynchronises
            client.conn.write(bytes(300))
            time.sleep(0.5)
            assert proc.poll() is None, "the simulator died"
            # still alive and answering: heartbeats keep coming and a command is acknowledged
            client.pump(0.5)
            hb_before = client.conn.messages["HEARTBEAT"]._timestamp
            client.pump(1.0)
            assert client.conn.messages["HEARTBEAT"]._timestamp > hb_before
            assert client.command(400, 1) in (0, 1)
            local = client.latest("LOCAL_POSITION_NED")
            assert all(math.isfinite(v) for v in (local.x, local.y, local.z, local.vx, local.vy, local.vz))
        finally:
            client.close()
