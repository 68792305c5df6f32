"""The embedded simulator's camera gimbal, and reading a gimbal's reports on the camera's side.

`SimGimbal` is a stabilised three-axis gimbal as PX4 and ArduPilot drive one: roll held level and
pitch held at `GimbalConfig.pitch_deg`, both relative to the horizon whatever the vehicle does;
yaw follows the vehicle's heading (follow mode) through a first-order lag, as follow-mode gimbals
smooth the vehicle's turns, or holds a North-referenced heading (yaw lock) when a command asks for
it. MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW (and ArduPilot's MAV_CMD_DO_MOUNT_CONTROL) set the pitch and
yaw, slewed at `max_rate_deg_s`.

It reports as the personality's autopilot does: PX4 (and ArduPilot 4.3+) GIMBAL_DEVICE_ATTITUDE_STATUS,
ROLL_LOCK | PITCH_LOCK and YAW_IN_VEHICLE_FRAME (follow) or YAW_LOCK | YAW_IN_EARTH_FRAME (lock), the
quaternion in that frame, delta_yaw the vehicle's yaw; ArduPilot 4.2's MOUNT_STATUS, centidegrees,
pitch and roll relative to the horizon and yaw relative to the vehicle's heading.

`GimbalReports` is the camera bridge's reading of those messages (sim_bridge imports nothing of
the companion's geometry): the orientation the rendered camera takes, from the same messages the
companion reads, so both see the same gimbal.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np
from pymavlink.quaternion import QuaternionBase

# GIMBAL_DEVICE_FLAGS / GIMBAL_MANAGER_FLAGS (the first 16 bits are the same)
ROLL_LOCK, PITCH_LOCK, YAW_LOCK = 4, 8, 16
YAW_IN_VEHICLE_FRAME, YAW_IN_EARTH_FRAME = 32, 64
MAV_MOUNT_MODE_MAVLINK_TARGETING = 2
PITCH_LIMITS_DEG = (-90.0, 30.0)


def wrap_pi(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of ZYX Euler angles, as MAVLink's ATTITUDE_QUATERNION relates them (pymavlink's)."""
    return tuple(float(v) for v in QuaternionBase([roll, pitch, yaw]).q)  # type: ignore[return-value]


def euler_from_quaternion(q) -> tuple[float, float, float]:
    roll, pitch, yaw = QuaternionBase([float(v) for v in q]).euler
    return float(roll), float(pitch), float(yaw)


@dataclass(frozen=True)
class GimbalConfig:
    pitch_deg: float = -45.0  # the pitch it holds relative to the horizon (the camera's mount pitch)
    yaw_time_constant_s: float = 0.3  # follow mode: how far behind the vehicle's turns its yaw lags
    max_rate_deg_s: float = 120.0  # slew limit of each axis
    report_hz: float = 10.0  # PX4 streams its report unasked at this rate; ArduPilot when asked

    def __post_init__(self) -> None:
        lo, hi = PITCH_LIMITS_DEG
        if not (math.isfinite(self.pitch_deg) and lo <= self.pitch_deg <= hi):
            raise ValueError(f"gimbal pitch must be between {lo:g} and {hi:g} degrees, not {self.pitch_deg!r}")
        if not (self.yaw_time_constant_s >= 0 and self.max_rate_deg_s > 0 and self.report_hz > 0):
            raise ValueError("gimbal yaw_time_constant_s must be >= 0, max_rate_deg_s and report_hz > 0")


class SimGimbal:
    """The gimbal's state: roll, pitch, yaw of the camera relative to the earth (radians)."""

    def __init__(self, config: GimbalConfig | None = None, vehicle_yaw: float = 0.0) -> None:
        self.cfg = config or GimbalConfig()
        self.roll = 0.0
        self.pitch = self.target_pitch = math.radians(self.cfg.pitch_deg)
        self.yaw = vehicle_yaw
        self.yaw_offset = 0.0  # follow mode: the heading it keeps relative to the vehicle's
        self.locked_yaw: float | None = None  # yaw lock: the North-referenced heading it keeps
        self.pitch_rate = self.yaw_rate = 0.0

    def step(self, dt: float, vehicle_yaw: float) -> None:
        max_rate = math.radians(self.cfg.max_rate_deg_s)
        pitch_rate = float(np.clip((self.target_pitch - self.pitch) / dt, -max_rate, max_rate))
        self.pitch += pitch_rate * dt
        target = self.locked_yaw if self.locked_yaw is not None else vehicle_yaw + self.yaw_offset
        error = wrap_pi(target - self.yaw)
        tau = max(self.cfg.yaw_time_constant_s, dt)
        yaw_rate = float(np.clip(error / tau, -max_rate, max_rate))
        self.yaw = wrap_pi(self.yaw + yaw_rate * dt)
        self.pitch_rate, self.yaw_rate = pitch_rate, yaw_rate

    def command(self, pitch_deg: float, yaw_deg: float, flags: int) -> bool:
        """MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW's angles (NaN: keep that axis): pitch relative to
        the horizon, yaw relative to North with GIMBAL_MANAGER_FLAGS_YAW_LOCK, else to the
        vehicle's heading. False for an angle out of range (the command is refused)."""
        lo, hi = PITCH_LIMITS_DEG
        if math.isfinite(pitch_deg):
            if not lo <= pitch_deg <= hi:
                return False
            self.target_pitch = math.radians(pitch_deg)
        if math.isfinite(yaw_deg):
            if abs(yaw_deg) > 360.0:
                return False
            if flags & YAW_LOCK:
                self.locked_yaw, self.yaw_offset = wrap_pi(math.radians(yaw_deg)), 0.0
            else:
                self.locked_yaw, self.yaw_offset = None, wrap_pi(math.radians(yaw_deg))
        elif flags & YAW_LOCK and self.locked_yaw is None:
            self.locked_yaw = self.yaw  # lock where it points now
        elif not flags & YAW_LOCK and self.locked_yaw is not None:
            self.locked_yaw = None  # back to following, at the offset it had
        return True

    def earth(self) -> tuple[float, float, float]:
        return self.roll, self.pitch, self.yaw

    def relative_yaw(self, vehicle_yaw: float) -> float:
        return wrap_pi(self.yaw - vehicle_yaw)

    # -- reports -----------------------------------------------------------------------------
    def send_device_attitude_status(self, mav, time_boot_ms: int, vehicle_yaw: float, vehicle_yaw_rate: float) -> None:
        """GIMBAL_DEVICE_ATTITUDE_STATUS as PX4 sends it for a gimbal it drives (gimbal_device_id 1:
        the autopilot is manager and device)."""
        locked = self.locked_yaw is not None
        flags = ROLL_LOCK | PITCH_LOCK | ((YAW_LOCK | YAW_IN_EARTH_FRAME) if locked else YAW_IN_VEHICLE_FRAME)
        yaw = self.yaw if locked else self.relative_yaw(vehicle_yaw)
        yaw_rate = self.yaw_rate if locked else self.yaw_rate - vehicle_yaw_rate
        mav.gimbal_device_attitude_status_send(0, 0, time_boot_ms, flags, quaternion_from_euler(self.roll, self.pitch, yaw),
                                               0.0, self.pitch_rate, yaw_rate, 0, vehicle_yaw, vehicle_yaw_rate, 1)

    def send_mount_status(self, mav, vehicle_yaw: float) -> None:
        """MOUNT_STATUS as ArduPilot 4.2 sends it: centidegrees, yaw relative to the vehicle."""
        mav.mount_status_send(0, 0, int(round(math.degrees(self.pitch) * 100)), int(round(math.degrees(self.roll) * 100)),
                              int(round(math.degrees(self.relative_yaw(vehicle_yaw)) * 100)),
                              MAV_MOUNT_MODE_MAVLINK_TARGETING)


def report_orientation(msg) -> tuple[float, float, float, bool] | None:
    """(roll, pitch, yaw, yaw is North-referenced) of a GIMBAL_DEVICE_ATTITUDE_STATUS or
    MOUNT_STATUS, read as the companion reads them (companion/gimbal.py documents the frames);
    None for anything implausible."""
    kind = msg.get_type()
    if kind == "GIMBAL_DEVICE_ATTITUDE_STATUS":
        q = [float(v) for v in msg.q]
        norm = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else math.nan
        if not abs(norm - 1.0) <= 0.1:
            return None
        flags = int(msg.flags)
        vehicle, earth = bool(flags & YAW_IN_VEHICLE_FRAME), bool(flags & YAW_IN_EARTH_FRAME)
        if vehicle and earth:
            return None
        north = earth or (not vehicle and bool(flags & YAW_LOCK))
        roll, pitch, yaw = euler_from_quaternion([v / norm for v in q])
        return roll, pitch, yaw, north
    if kind == "MOUNT_STATUS":
        a, b, c = int(msg.pointing_a), int(msg.pointing_b), int(msg.pointing_c)
        if abs(a) > 9000 or abs(b) > 18000 or abs(c) > 36000:
            return None
        return math.radians(b / 100.0), math.radians(a / 100.0), math.radians(c / 100.0), False
    return None


class GimbalReports:
    """The newest gimbal reports by the autopilot's time; `earth_at(t, vehicle_yaw)` the camera's
    earth-frame (roll, pitch, yaw) at time t: the newest report at or before t (the nearest when
    all are later), none when it is more than `max_age_s` from t."""

    def __init__(self, maxlen: int = 64, max_age_s: float = 1.0) -> None:
        self.max_age_s = max_age_s
        self._reports: deque[tuple[float, float, float, float, bool]] = deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def add(self, t: float, msg) -> None:
        orientation = report_orientation(msg)
        if orientation is not None:
            with self._lock:
                self._reports.append((t, *orientation))

    def earth_at(self, t: float, vehicle_yaw: float) -> tuple[float, float, float] | None:
        with self._lock:
            reports = list(self._reports)
        if not reports:
            return None
        before = [r for r in reports if r[0] <= t + 1e-9]
        t0, roll, pitch, yaw, north = before[-1] if before else min(reports, key=lambda r: abs(r[0] - t))
        if abs(t - t0) > self.max_age_s:
            return None
        return roll, pitch, wrap_pi(yaw if north else yaw + vehicle_yaw)
