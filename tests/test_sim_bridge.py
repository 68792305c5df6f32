"""The bridge renders frames from the pose a MAVLink vehicle reports, on the autopilot's clock."""

import math
import socket

import numpy as np

from sim_bridge.bridge import SimCameraBridge
from sim_bridge.camera import CameraConfig
from sim_bridge.world import World, WorldConfig
from tests.sim_helpers import Client, free_port, simulator


def test_bridge_follows_the_vehicle_pose_and_clock(tmp_path):
    api, cam_port = free_port(), free_port()
    world = World.build(WorldConfig(seed=4, trees=0, bridge=False))
    with simulator("px4", f"udpout:127.0.0.1:{api}", tmp_path / "sim.log", "--speed", "4",
                   "--mavlink", f"udpout:127.0.0.1:{cam_port}"):
        client = Client(f"udpin:127.0.0.1:{api}")
        bridge = SimCameraBridge(f"udpin:127.0.0.1:{cam_port}", world, CameraConfig(width=320, height=240))
        try:
            first_pose = bridge.wait_ready(timeout=20)
            first = bridge.read()
            assert first.image.shape == (240, 320, 3) and first.image.dtype == np.uint8
            client.wait_until(lambda: client.command(400, 1) == 0, timeout=10, what="arm")
            assert client.command(22, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 8.0) == 0
            client.wait_until(lambda: bridge.poses.latest().position_ned[2] < -7.0, timeout=20, what="bridge sees climb")
            later = bridge.read()
            assert later.sim_time > first.sim_time + 1.0, "the world advances on the autopilot's clock"
            assert later.capture_time > first.capture_time
            assert later.pose.position_ned[2] < first_pose.position_ned[2] - 6.0
            assert not np.array_equal(later.image, first.image)
        finally:
            bridge.close()
            client.close()


def test_bridge_requests_streams_from_ardupilot(tmp_path):
    port = free_port(socket.SOCK_STREAM)
    with simulator("ardupilot", f"tcpin:127.0.0.1:{port}", tmp_path / "sim.log", "--speed", "4", "--boot-time", "4"):
        bridge = SimCameraBridge(f"tcp:127.0.0.1:{port}", World.build(WorldConfig(seed=1, trees=0)),
                                 CameraConfig(width=160, height=120))
        try:
            pose = bridge.wait_ready(timeout=20)  # only possible if the bridge asked: ArduPilot sends nothing unasked
            assert abs(pose.position_ned[2]) < 0.5 and bridge.read() is not None
        finally:
            bridge.close()
