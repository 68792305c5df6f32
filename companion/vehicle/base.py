"""The `VehicleLink` protocol and the vehicle state the rest of the companion reads.

Units are in the names' sense: metres, seconds, radians, local NED. Times are monotonic
seconds on the companion's clock (when the message arrived), plus the autopilot's boot clock.
"""

from __future__ import annotations

import copy
import logging
import math
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from tracker.errors import StatrackError

from ..clock import LockstepClock, MonotonicClock
from ..gimbal import GimbalAttitude

log = logging.getLogger(__name__)


class LinkError(StatrackError, RuntimeError):
    """The autopilot refused, did not answer, or the connection failed."""


class OperatorTakeover(LinkError):
    """Someone else (a pilot's switch, a ground station) put the vehicle in a mode the companion
    did not choose before the follow began: control is theirs from then on."""


@dataclass
class VehicleState:
    position_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0
    armed: bool = False
    landed: bool = True
    mode: str = "UNKNOWN"
    custom_mode: int = 0
    prearm_ok: bool = False
    home_amsl_m: float | None = None
    last_heartbeat: float | None = None
    position_time: float | None = None
    attitude_time: float | None = None
    boot_time_s: float | None = None
    battery_pct: float | None = None  # the autopilot's remaining charge, 0-100; None: not reported

    def copy(self) -> "VehicleState":
        return copy.deepcopy(self)

    @property
    def last_heard(self) -> float | None:
        """When the autopilot was last heard from at all (heartbeat or telemetry): what link-loss
        detection goes by. A 1 Hz heartbeat alone misses two in a row on a link that loses 30%,
        while the telemetry at 20-50 Hz shows the link is there."""
        times = [t for t in (self.last_heartbeat, self.position_time, self.attitude_time) if t is not None]
        return max(times) if times else None


MAX_POSITION_M, MAX_SPEED_MS, MAX_RATE_RADS = 1e6, 1e3, 100.0


def telemetry_plausible(msg) -> bool:
    """ATTITUDE or LOCAL_POSITION_NED fields a vehicle can have: finite, roll and pitch within half
    a turn, yaw within a turn (some send 0..2 pi), positions within 1000 km, speeds below 1 km/s. Anything else came from a corrupted or
    hostile packet (MAVLink's CRC does not stop a sender that means it) and must not reach the
    geometry or the pose history."""
    if msg.get_type() == "ATTITUDE":
        limits = ((msg.roll, math.pi), (msg.pitch, math.pi), (msg.yaw, 2 * math.pi))
        rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        return all(math.isfinite(v) and abs(v) <= limit for v, limit in limits) \
            and all(math.isfinite(v) and abs(v) <= MAX_RATE_RADS for v in rates)
    position, velocity = (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
    return all(math.isfinite(v) and abs(v) <= MAX_POSITION_M for v in position) \
        and all(math.isfinite(v) and abs(v) <= MAX_SPEED_MS for v in velocity)


class PoseHistory:
    """Recent (time, roll, pitch, yaw, position) samples, so geometry can use the attitude at a
    frame's capture time (interpolated) rather than the newest one: every frame and telemetry
    sample carries a timestamp from the same clock."""

    def __init__(self, maxlen: int = 256) -> None:
        import collections
        import threading

        self._samples: collections.deque = collections.deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def add(self, t: float, roll: float, pitch: float, yaw: float, position_ned: np.ndarray) -> None:
        with self._lock:
            self._samples.append((t, roll, pitch, yaw, np.asarray(position_ned, dtype=float).copy()))

    def times(self) -> list[float]:
        """The kept samples' times, oldest first: how often telemetry was taken in."""
        with self._lock:
            return [sample[0] for sample in self._samples]

    def at(self, t: float) -> tuple[float, float, float, np.ndarray] | None:
        import math

        with self._lock:
            samples = list(self._samples)
        if not samples:
            return None
        if t <= samples[0][0]:
            return samples[0][1:]
        if t >= samples[-1][0]:
            return samples[-1][1:]
        for (t0, r0, p0, y0, x0), (t1, r1, p1, y1, x1) in zip(samples, samples[1:]):
            if t0 <= t <= t1:
                w = (t - t0) / max(t1 - t0, 1e-9)
                dy = math.atan2(math.sin(y1 - y0), math.cos(y1 - y0))
                return r0 + w * (r1 - r0), p0 + w * (p1 - p0), y0 + w * dy, x0 + w * (x1 - x0)
        return samples[-1][1:]


def state_at(state: VehicleState, history: PoseHistory, t: float) -> VehicleState:
    """`state` with attitude and position taken from the history at time t."""
    sample = history.at(t)
    if sample is not None:
        state.roll, state.pitch, state.yaw, state.position_ned = sample[0], sample[1], sample[2], sample[3].copy()
    return state


def battery_percent(value: float | None) -> float | None:
    """A reported remaining charge as 0-100, or None where the autopilot does not know it (MAVLink
    sends -1, MAVSDK NaN) or the number is not a charge at all."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) and 0.0 <= value <= 100.0 else None


def check_not_taken_over(link: "VehicleLink", since: float, state: VehicleState | None = None) -> None:
    """Raise OperatorTakeover if a heartbeat newer than `since` (the moment the companion's own
    mode change was accepted) shows a mode the companion did not choose."""
    st = state or link.snapshot()
    if st.last_heartbeat is not None and st.last_heartbeat > since and not link.companion_mode_active(st):
        raise OperatorTakeover(f"the operator took over: the autopilot is in {st.mode}")


def wait_for_altitude(link: "VehicleLink", altitude_m: float, timeout: float, since: float | None = None) -> None:
    """Block until the vehicle is within 0.5 m of `altitude_m` above home, or raise LinkError.
    Waits on the link's clock (simulated time in lockstep). With `since` (when the takeoff was
    accepted), a mode the companion did not choose, shown after it, raises OperatorTakeover: a
    pilot who takes over during the climb keeps the vehicle."""
    clock = link.clock
    end = clock.now() + timeout
    while clock.now() < end:
        st = link.snapshot()
        if since is not None:
            check_not_taken_over(link, since, st)
        if -st.position_ned[2] >= altitude_m - 0.5:
            return
        clock.sleep(0.1)
    raise LinkError(f"did not reach {altitude_m:.1f} m within {timeout:.0f} s")


def arm_when_ready(link: "VehicleLink", try_arm: Callable[[], str | None], refusal_reason: Callable[[], str | None],
                   timeout: float, retry_s: float = 1.0) -> None:
    """Arm, retrying while the autopilot refuses, until `timeout` on the link's clock.

    A readiness flag is no promise that arming will be accepted: ArduPilot's SYS_STATUS pre-arm
    bit covers its GPS/EKF checks only in the modes that need a position, and its boot ends by
    forcing STABILIZE, so a companion that waited for the flag can still be refused (and one
    that trusted it would arm in the wrong mode). Refusals are therefore retried, and the
    autopilot's own reason (ArduPilot's "PreArm: ..." text) is logged whenever it changes, so a
    vehicle that never becomes ready says why. `try_arm` makes one attempt and returns None once
    armed, else what the autopilot answered; `refusal_reason` gives the newest reason it stated."""
    clock = link.clock
    end = clock.now() + timeout
    logged = None
    while True:
        answer = try_arm()
        if answer is None:
            if logged is not None:
                log.info("armed after the autopilot had refused (%s)", logged)
            return
        reason = refusal_reason() or answer
        if reason != logged:
            log.info("arming refused: %s; retrying for up to %.0f s more", reason, max(end - clock.now(), 0.0))
            logged = reason
        if clock.now() + retry_s > end:
            raise LinkError(f"arming refused for {timeout:.0f} s: {reason}")
        clock.sleep(retry_s)


class VehicleLink(Protocol):
    name: str
    autopilot: str
    clock: "MonotonicClock | LockstepClock"  # the companion's one clock, which the link waits on

    def connect(self, timeout: float = 30.0) -> VehicleState: ...

    def wait_ready(self, timeout: float = 120.0) -> None: ...

    def arm_and_takeoff(self, altitude_m: float, timeout: float = 60.0, arm_timeout: float = 30.0) -> None: ...

    def start_follow(self) -> None: ...

    def follow_mode_active(self, state: VehicleState | None = None) -> bool: ...

    def companion_mode_active(self, state: VehicleState | None = None) -> bool: ...

    def send_velocity(self, north: float, east: float, down: float, yaw_rate: float) -> None: ...

    def snapshot(self) -> VehicleState: ...

    def gimbal_at(self, t: float) -> "GimbalAttitude | None":
        """The gimbal's reported attitude at time t, or None (no gimbal, or none reported near t):
        the camera model's fixed mount is used then. A link without it counts as None."""
        ...

    def hold(self) -> int: ...

    def return_home(self) -> int: ...

    def land(self) -> int: ...

    def close(self) -> None: ...
