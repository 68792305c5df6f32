"""Follow controller (a PX4 FlightTask-like lifecycle: activate, update each cycle, setpoint):
keep a stand-off distance and height, face the target, feed the target's velocity forward, and
limit speed, acceleration and yaw rate. Output is a velocity setpoint in local NED plus yaw rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FollowConfig:
    standoff_m: float = 15.0
    height_m: float = 15.0
    max_speed: float = 12.0
    max_vertical_speed: float = 2.0
    max_accel: float = 4.0
    max_yaw_rate_deg: float = 60.0
    position_gain: float = 0.5
    height_gain: float = 0.8
    yaw_gain: float = 1.5
    feedforward: float = 1.0
    no_yaw_radius_m: float = 2.0  # don't chase the bearing when nearly above the target


@dataclass
class VelocitySetpoint:
    north: float
    east: float
    down: float
    yaw_rate: float  # rad/s

    def finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.north, self.east, self.down, self.yaw_rate))

    @classmethod
    def zero(cls) -> "VelocitySetpoint":
        return cls(0.0, 0.0, 0.0, 0.0)


class FollowController:
    def __init__(self, cfg: FollowConfig | None = None) -> None:
        self.cfg = cfg or FollowConfig()
        self._last = np.zeros(3)

    def activate(self, vehicle_velocity_ned: np.ndarray) -> None:
        """Start from the vehicle's current velocity so the first setpoints do not jerk."""
        self._last = np.asarray(vehicle_velocity_ned, dtype=float).copy()

    def update(self, dt: float, vehicle_ned: np.ndarray, vehicle_yaw: float, target_ne: np.ndarray,
               target_velocity_ne: np.ndarray) -> VelocitySetpoint:
        cfg = self.cfg
        offset = vehicle_ned[:2] - target_ne
        distance = float(np.hypot(*offset))
        if distance > 1e-3:
            direction = offset / distance
        else:  # on top of the target: fall back behind its motion, else behind the current heading
            speed = float(np.hypot(*target_velocity_ne))
            direction = -target_velocity_ne / speed if speed > 0.3 else -np.array([math.cos(vehicle_yaw),
                                                                                  math.sin(vehicle_yaw)])
        desired = target_ne + cfg.standoff_m * direction
        horizontal = cfg.feedforward * np.asarray(target_velocity_ne, float) + cfg.position_gain * (desired - vehicle_ned[:2])
        speed = float(np.hypot(*horizontal))
        if speed > cfg.max_speed:
            horizontal *= cfg.max_speed / speed
        down = float(np.clip(cfg.height_gain * (-cfg.height_m - vehicle_ned[2]), -cfg.max_vertical_speed,
                             cfg.max_vertical_speed))
        command = np.array([horizontal[0], horizontal[1], down])
        step = command - self._last
        limit = cfg.max_accel * max(dt, 1e-3)
        norm = float(np.linalg.norm(step))
        if norm > limit:
            command = self._last + step * (limit / norm)
        self._last = command
        yaw_rate = 0.0
        if distance > cfg.no_yaw_radius_m:
            bearing = math.atan2(-offset[1], -offset[0])
            error = math.atan2(math.sin(bearing - vehicle_yaw), math.cos(bearing - vehicle_yaw))
            max_rate = math.radians(cfg.max_yaw_rate_deg)
            yaw_rate = float(np.clip(cfg.yaw_gain * error, -max_rate, max_rate))
        return VelocitySetpoint(float(command[0]), float(command[1]), float(command[2]), yaw_rate)
