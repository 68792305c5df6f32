"""Multicopter motion for the embedded autopilot: a velocity loop with first-order response,
acceleration, tilt, speed and yaw-rate limits, optional wind with drag, ground contact, and an
attitude consistent with the commanded acceleration. Units: metres, seconds, radians, NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

GRAVITY = 9.80665


@dataclass(frozen=True)
class VehicleLimits:
    velocity_time_constant_s: float = 0.6
    max_horizontal_accel: float = 4.0
    max_vertical_accel: float = 3.0
    max_tilt_rad: float = math.radians(35.0)
    max_horizontal_speed: float = 12.0
    max_climb_speed: float = 3.0
    max_descent_speed: float = 1.5
    max_yaw_rate: float = math.radians(90.0)
    yaw_time_constant_s: float = 0.3
    yaw_gain: float = 2.0  # yaw-angle targets: rate = gain * error
    position_gain: float = 1.0  # position targets and holds: velocity = gain * error
    drag: float = 0.0  # 1/s; with wind, drag pushes the vehicle downwind (steady-state error)


@dataclass
class Command:
    """What the flight mode asks of the velocity loop this step."""

    velocity_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rate: float | None = None  # rad/s
    yaw: float | None = None  # rad; used when yaw_rate is None


@dataclass
class MulticopterState:
    position_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acceleration_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    yaw_rate: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0
    on_ground: bool = True

    @property
    def altitude_m(self) -> float:
        return -float(self.position_ned[2])


def wrap_pi(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Multicopter:
    def __init__(self, limits: VehicleLimits | None = None, wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.limits = limits or VehicleLimits()
        self.wind = np.asarray(wind_ned, dtype=np.float64)
        self.state = MulticopterState()

    def body_to_ned(self, vector_frd: np.ndarray) -> np.ndarray:
        """Heading-relative (forward, right, down) to NED: yaw rotation only, as ArduPilot and PX4 treat BODY_NED."""
        c, s = math.cos(self.state.yaw), math.sin(self.state.yaw)
        f, r, d = vector_frd
        return np.array([c * f - s * r, s * f + c * r, d])

    def step(self, dt: float, command: Command, armed: bool) -> None:
        st, lim = self.state, self.limits
        if not armed:
            st.velocity_ned[:] = 0.0
            st.acceleration_ned[:] = 0.0
            st.yaw_rate = st.roll = st.pitch = st.roll_rate = st.pitch_rate = 0.0
            st.on_ground = st.position_ned[2] >= -0.05
            return
        target = np.array(command.velocity_ned, dtype=np.float64)
        speed_xy = float(np.hypot(target[0], target[1]))
        if speed_xy > lim.max_horizontal_speed:
            target[:2] *= lim.max_horizontal_speed / speed_xy
        target[2] = float(np.clip(target[2], -lim.max_climb_speed, lim.max_descent_speed))
        accel = (target - st.velocity_ned) / lim.velocity_time_constant_s
        max_xy = min(lim.max_horizontal_accel, GRAVITY * math.tan(lim.max_tilt_rad))
        norm_xy = float(np.hypot(accel[0], accel[1]))
        if norm_xy > max_xy:
            accel[:2] *= max_xy / norm_xy
        accel[2] = float(np.clip(accel[2], -lim.max_vertical_accel, lim.max_vertical_accel))
        commanded_accel = accel.copy()
        accel = accel + lim.drag * (self.wind - st.velocity_ned)
        st.velocity_ned = st.velocity_ned + accel * dt
        st.position_ned = st.position_ned + st.velocity_ned * dt
        if st.position_ned[2] >= 0.0:  # ground contact
            st.position_ned[2] = 0.0
            if st.velocity_ned[2] > 0.0:
                st.velocity_ned[2] = 0.0
            st.velocity_ned[:2] *= 0.0 if target[2] >= 0 else 1.0
            accel[:] = 0.0
            commanded_accel[:] = 0.0
        st.on_ground = st.position_ned[2] >= -0.05 and st.velocity_ned[2] >= -0.05
        st.acceleration_ned = accel

        if command.yaw_rate is not None:
            rate_target = command.yaw_rate
        elif command.yaw is not None:
            rate_target = lim.yaw_gain * wrap_pi(command.yaw - st.yaw)
        else:
            rate_target = 0.0
        rate_target = float(np.clip(rate_target, -lim.max_yaw_rate, lim.max_yaw_rate))
        st.yaw_rate += (rate_target - st.yaw_rate) * min(dt / lim.yaw_time_constant_s, 1.0)
        st.yaw = wrap_pi(st.yaw + st.yaw_rate * dt)

        # Attitude that produces the commanded horizontal acceleration (thrust tilts into it).
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        forward = c * commanded_accel[0] + s * commanded_accel[1]
        right = -s * commanded_accel[0] + c * commanded_accel[1]
        pitch = -math.atan2(forward, GRAVITY)
        roll = math.atan2(right * math.cos(pitch), GRAVITY)
        st.pitch_rate, st.roll_rate = (pitch - st.pitch) / dt, (roll - st.roll) / dt
        st.pitch, st.roll = pitch, roll
