"""The bridge: reads the pose of any MAVLink vehicle (the embedded simulator, PX4 SITL, ArduPilot
SITL) over its own connection and serves rendered camera frames, stamped at capture, so a
follow mission can run against a real SITL autopilot that has no camera.

The world runs on the autopilot's boot clock (time_boot_ms), so target motion stays in step
with simulated time at any SITL speed-up. The bridge asks for ATTITUDE and LOCAL_POSITION_NED
with MAV_CMD_SET_MESSAGE_INTERVAL (ArduPilot sends nothing unasked) and renders at the pose
interpolated to the newest telemetry time.

With a lockstep clock (the companion's `companion.clock.LockstepClock`, passed in as `clock`) the
bridge's link is a lockstep endpoint too: it allows each simulated step, asks for its telemetry
at simulated times, and the clock waits until its receiver has seen the simulator's end-of-step
marker, so a frame rendered at simulated time t sees exactly the telemetry sent up to t.

With `signing` the bridge's link is signed like the companion's own (an autopilot with signing
on drops its unsigned stream requests and lockstep allowances) and accepts only signed telemetry.

Where the vehicle reports a gimbal (GIMBAL_DEVICE_ATTITUDE_STATUS, ArduPilot's MOUNT_STATUS; asked
for at the telemetry rate), the camera renders from the gimbal's reported orientation at the
pose's time instead of the configured mount: the same messages the companion reads, so the
camera and the companion's geometry see the same gimbal. MOUNT_STATUS carries no time: it is
placed at the newest autopilot time the link has seen.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from companion.mavlink_signing import SigningConfig, enable_signing  # noqa: E402

from .camera import Camera, CameraConfig, Pose, RenderedFrame  # noqa: E402
from .gimbal import GimbalReports  # noqa: E402
from .world import World, WorldConfig  # noqa: E402

log = logging.getLogger(__name__)


class BridgeError(RuntimeError):
    pass


class StartWhenUp:
    """World time for an autopilot that was started apart from the companion (SITL, or
    `statrack sim` on its own), whose boot clock may have run for minutes: the world stands still
    at time 0 until the vehicle first climbs `height_m` above where the bridge first saw it, and
    runs on the autopilot's clock from then on. So the target waits for the vehicle however long
    its boot, arming and takeoff take."""

    def __init__(self, height_m: float) -> None:
        self.height_m = float(height_m)
        self._ground_down: float | None = None
        self._up_at: float | None = None

    def __call__(self, pose: Pose) -> float:
        down = float(pose.position_ned[2])
        if self._ground_down is None:
            self._ground_down = down
        if self._up_at is None and self._ground_down - down >= self.height_m:
            self._up_at = pose.time_s
            log.info("the vehicle is up at %.1f s on the autopilot's clock: the world starts", pose.time_s)
        return 0.0 if self._up_at is None else pose.time_s - self._up_at


@dataclass
class CapturedFrame:
    """A frame as a FrameSource hands it on: RGB image, monotonic capture time, and simulator truth."""

    image: np.ndarray
    capture_time: float
    sim_time: float
    truth: object
    pose: Pose


class PoseBuffer:
    """Recent poses by autopilot time; the newest complete pose, or one interpolated to a time."""

    def __init__(self, maxlen: int = 200) -> None:
        self.attitude: deque[tuple[float, float, float, float, float]] = deque(maxlen=maxlen)
        self.position: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=maxlen)
        self.lock = threading.Lock()

    def add_attitude(self, t: float, roll: float, pitch: float, yaw: float, yaw_rate: float) -> None:
        with self.lock:
            self.attitude.append((t, roll, pitch, yaw, yaw_rate))

    def add_position(self, t: float, pos: np.ndarray, vel: np.ndarray) -> None:
        with self.lock:
            self.position.append((t, pos, vel))

    def latest(self) -> Pose | None:
        with self.lock:
            if not self.attitude or not self.position:
                return None
            t_pos, pos, vel = self.position[-1]
            t = max(t_pos, self.attitude[-1][0])
            att = self._attitude_at(t)
        # extrapolate the position to the attitude's time (they arrive at different instants)
        return Pose(t, pos + vel * (t - t_pos), att[0], att[1], att[2], vel.copy(), att[3])

    def _attitude_at(self, t: float) -> tuple[float, float, float, float]:
        items = list(self.attitude)
        if t >= items[-1][0] or len(items) == 1:
            return items[-1][1:]
        for i in range(len(items) - 1, 0, -1):
            (t0, *a0), (t1, *a1) = items[i - 1], items[i]
            if t0 <= t <= t1:
                w = (t - t0) / max(t1 - t0, 1e-9)
                yaw = a0[2] + w * math.atan2(math.sin(a1[2] - a0[2]), math.cos(a1[2] - a0[2]))
                return (a0[0] + w * (a1[0] - a0[0]), a0[1] + w * (a1[1] - a0[1]), yaw, a1[3])
        return items[0][1:]


class SimCameraBridge:
    """A FrameSource over MAVLink: `read()` returns the newest rendered frame, never a queue."""

    def __init__(self, url: str, world: World | None = None, camera: CameraConfig | None = None,
                 telemetry_hz: float = 50.0, target_system: int = 1, seed: int = 0, clock=None,
                 images: bool = True, world_time: Callable[[Pose], float] | None = None,
                 signing: SigningConfig | None = None) -> None:
        self.url = url
        # the world's time for a pose (None: the autopilot's boot clock itself, as the embedded
        # simulator started with the companion has it)
        self.world_time = world_time
        self.world = world or World.build(WorldConfig(seed=seed))
        self.camera = Camera(self.world, camera, seed=seed)
        self.telemetry_hz = telemetry_hz
        self.target_system = target_system
        self.poses = PoseBuffer()
        self.gimbal = GimbalReports()
        self._boot_time_s = 0.0  # the newest autopilot time seen: MOUNT_STATUS has none of its own
        # tcp: the simulator may still be starting: ten one-second tries, not pymavlink's three
        self.conn = mavutil.mavlink_connection(url, source_system=target_system, source_component=100, retries=10)
        self.signing = enable_signing(self.conn, signing, f"camera link {url}")
        self.gimbal_pitch_deg: float | None = None
        self.clock = clock  # None: the wall clock
        # False: frames carry the truth only (no image), for a tracker that reads only the truth and
        # a run that records nothing: the truth is the same code as the render's, at a quarter the cost
        self.images = images
        self._lockstep = bool(clock is not None and getattr(clock, "simulated", False))
        self._marker_ms = -1
        self._marker = threading.Condition()
        self._next_stream_request_ms = 0
        if self._lockstep:
            clock.add_endpoint(self)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="sim-bridge", daemon=True)
        self._last_request = -math.inf
        self._thread.start()

    # -- telemetry ---------------------------------------------------------------------------
    def _request_streams(self) -> None:
        # a vehicle without a gimbal refuses the two gimbal reports; the others are always there
        for msg_id in (mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                       mavutil.mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
                       mavutil.mavlink.MAVLINK_MSG_ID_MOUNT_STATUS):
            self.conn.mav.command_long_send(self.target_system, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                            msg_id, 1e6 / self.telemetry_hz, 0, 0, 0, 0, 0)

    def _receive(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            if not self._lockstep and now - self._last_request > 2.0 \
                    and (not self.poses.position or not self.poses.attitude):
                self._last_request = now
                try:
                    self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_CAMERA, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                                 0, 0, 0)
                    self._request_streams()
                except OSError:
                    pass
            try:
                msg = self.conn.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "SYSTEM_TIME",
                                                 "GIMBAL_DEVICE_ATTITUDE_STATUS", "MOUNT_STATUS"],
                                           blocking=True, timeout=0.1)
            except (OSError, ValueError) as exc:
                log.debug("bridge receive error: %s", exc)
                time.sleep(0.1)
                continue
            if msg is None or msg.get_srcSystem() != self.target_system:
                continue
            if msg.get_type() == "SYSTEM_TIME":
                if self._lockstep and msg.get_srcComponent() == 1:
                    with self._marker:  # end of a lockstep step: its telemetry is in the buffer
                        self._marker_ms = max(self._marker_ms, int(msg.time_boot_ms))
                        self._marker.notify_all()
                continue
            if msg.get_type() in ("MOUNT_STATUS", "GIMBAL_DEVICE_ATTITUDE_STATUS"):
                # time_boot_ms is the autopilot's clock only when the autopilot sent it (a gimbal
                # device has its own); otherwise the newest autopilot time seen
                own_clock = msg.get_type() != "MOUNT_STATUS" and msg.get_srcComponent() == 1
                self.gimbal.add(msg.time_boot_ms / 1000.0 if own_clock else self._boot_time_s, msg)
                continue
            t = self._boot_time_s = msg.time_boot_ms / 1000.0
            if msg.get_type() == "ATTITUDE":
                self.poses.add_attitude(t, msg.roll, msg.pitch, msg.yaw, msg.yawspeed)
            else:
                self.poses.add_position(t, np.array([msg.x, msg.y, msg.z]), np.array([msg.vx, msg.vy, msg.vz]))

    # -- lockstep endpoint ---------------------------------------------------------------------
    def lockstep_request(self, t_ms: int) -> None:
        # until the first marker the request may not have reached the simulator (a UDP client cannot
        # send before it has heard from it): ask with every request until then
        if self._marker_ms < 0 or (t_ms >= self._next_stream_request_ms
                                   and (not self.poses.position or not self.poses.attitude)):
            self._next_stream_request_ms = t_ms + 2000  # ask again every 2 s of simulated time until answered
            self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_CAMERA, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                         0, 0, 0)
            self._request_streams()
        self.conn.mav.system_time_send(0, t_ms)

    def lockstep_marker(self, t_ms: int, wait_s: float) -> int:
        """The newest end-of-step marker seen, after waiting up to wait_s for one at t_ms or later
        (everything the link received before that marker has been handled by then)."""
        with self._marker:
            self._marker.wait_for(lambda: self._marker_ms >= t_ms, wait_s)
            return self._marker_ms

    def wait_ready(self, timeout: float = 30.0) -> Pose:
        now = self.clock.now if self.clock is not None else time.monotonic
        sleep = self.clock.sleep if self.clock is not None else time.sleep
        end = now() + timeout
        while now() < end:
            pose = self.poses.latest()
            if pose is not None:
                return pose
            sleep(0.05)
        raise BridgeError(f"no ATTITUDE and LOCAL_POSITION_NED from system {self.target_system} on {self.url} "
                          f"within {timeout:.0f} s")

    # -- FrameSource -------------------------------------------------------------------------
    def read(self) -> CapturedFrame | None:
        pose = self.poses.latest()
        if pose is None:
            return None
        pose.gimbal_pitch_deg = self.gimbal_pitch_deg
        pose.camera_attitude = self.gimbal.earth_at(pose.time_s, pose.yaw)
        # the world is rendered at its own time; the frame keeps the autopilot's
        seen = pose if self.world_time is None else replace(pose, time_s=self.world_time(pose))
        captured_at = self.clock.now() if self.clock is not None else time.monotonic()
        if not self.images:
            return CapturedFrame(None, captured_at, pose.time_s, self.camera.truth(seen), pose)
        frame: RenderedFrame = self.camera.render(seen)
        return CapturedFrame(frame.image, captured_at, pose.time_s, frame.truth, pose)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.signing is not None:
            self.signing.log_summary()
        try:
            self.conn.close()
        except OSError:
            pass

    def __enter__(self) -> "SimCameraBridge":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
