"""Camera geometry for following: pixel -> ray in NED (intrinsics, mount or gimbal pitch, vehicle
attitude at the frame's capture time) -> point on flat ground, given the height above ground.

Axes: camera x right, y down, z forward; body x forward, y right, z down; NED world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CAM_IN_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def rotation_ned_from_body(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                              math.sin(yaw))
    return np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                     [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                     [-sp, sr * cp, cr * cp]])


@dataclass(frozen=True)
class CameraModel:
    width: int = 640
    height: int = 480
    hfov_deg: float = 80.0
    mount_pitch_deg: float = -45.0
    gimbal: bool = True  # roll/pitch stabilised: the camera sees only vehicle yaw plus pitch

    @property
    def fx(self) -> float:
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    def rotation(self, roll: float, pitch: float, yaw: float, gimbal_pitch_deg: float | None = None) -> np.ndarray:
        """R_ned_from_camera at the given vehicle attitude."""
        cam_pitch = gimbal_pitch_deg if (self.gimbal and gimbal_pitch_deg is not None) else self.mount_pitch_deg
        mount = rotation_ned_from_body(0.0, math.radians(cam_pitch), 0.0)
        body = rotation_ned_from_body(0.0, 0.0, yaw) if self.gimbal else rotation_ned_from_body(roll, pitch, yaw)
        return body @ mount @ CAM_IN_BODY

    def ray_ned(self, u: float, v: float, roll: float, pitch: float, yaw: float,
                gimbal_pitch_deg: float | None = None) -> np.ndarray:
        f = self.fx
        ray_cam = np.array([(u - self.width / 2) / f, (v - self.height / 2) / f, 1.0])
        ray = self.rotation(roll, pitch, yaw, gimbal_pitch_deg) @ ray_cam
        return ray / np.linalg.norm(ray)

    def ground_point(self, u: float, v: float, vehicle_ned: np.ndarray, roll: float, pitch: float, yaw: float,
                     ground_down: float = 0.0, gimbal_pitch_deg: float | None = None) -> np.ndarray | None:
        """(north, east) where the pixel's ray meets the ground, or None at or above the horizon."""
        ray = self.ray_ned(u, v, roll, pitch, yaw, gimbal_pitch_deg)
        height = ground_down - float(vehicle_ned[2])
        if ray[2] <= 1e-3 or height <= 0.1:
            return None
        scale = height / ray[2]
        point = vehicle_ned[:2] + scale * ray[:2]
        if not np.isfinite(point).all() or scale > 2000.0:
            return None
        return point

    def box_foot(self, box: tuple[float, float, float, float]) -> tuple[float, float]:
        """The pixel the box stands on: its centre (targets are seen from above, flat on the ground)."""
        x, y, w, h = box
        return x + w / 2, y + h / 2
