"""Camera geometry for following: pixel -> ray in NED (intrinsics, lens distortion, and the camera's
orientation at the frame's capture time) -> point on flat ground, given the height above ground.

The camera's orientation is either a reported gimbal attitude in the earth frame (`camera_attitude`:
roll, pitch, yaw of the camera's forward axis, e.g. `companion.gimbal.GimbalAttitude.earth`), or,
where no gimbal reports, the vehicle's attitude and the model's fixed mount (`mount_pitch_deg`, on
an assumed roll/pitch-stabilised mount when `gimbal`, else fixed to the body).

Axes: camera x right, y down, z forward; body (and gimbal) x forward, y right, z down; NED world.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.errors import StatrackError

CAM_IN_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

# the lengths cv2.undistortPoints accepts: k1,k2,p1,p2[,k3[,k4,k5,k6[,s1..s4[,tx,ty]]]]
DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)

# cv2.undistortPoints stops after 5 fixed-point iterations by default, which leaves a strongly
# distorted corner pixel off by a visible fraction of a pixel; these criteria run it to convergence
# (EPS: the reprojection error in pixels; COUNT kept so it cannot loop for ever)
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)


def _undistort_points(pixels: np.ndarray, camera_matrix: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """Normalised image coordinates (N, 1, 2) of distorted pixels (N, 1, 2), by OpenCV.

    OpenCV 4 takes termination criteria through undistortPointsIter; OpenCV 5 dropped that name
    and takes them as undistortPoints' `criteria` argument."""
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(pixels, camera_matrix, distortion, None, None, _UNDISTORT_CRITERIA)
    return cv2.undistortPoints(pixels, camera_matrix, distortion, criteria=_UNDISTORT_CRITERIA)


class CameraError(StatrackError, ValueError):
    """A camera model or calibration the geometry cannot use, or a frame that does not fit it.

    A ValueError too, so code that rebuilds a camera from stored settings and catches ValueError
    (a recording's replay) reports it as a bad setting."""


def rotation_ned_from_body(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                              math.sin(yaw))
    return np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                     [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                     [-sp, sr * cp, cr * cp]])


def camera_rotation_ned(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R_ned_from_camera of a camera whose forward axis has this attitude in the earth frame
    (ZYX Euler, radians): a gimbal's reported attitude, with no vehicle attitude or mount in it."""
    return rotation_ned_from_body(roll, pitch, yaw) @ CAM_IN_BODY


def _finite(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with optional OpenCV lens distortion, mounted on the vehicle.

    Without intrinsics it is the ideal camera of `hfov_deg`: square pixels (fx = fy from the
    horizontal field of view) and the principal point at the image centre. A calibrated camera
    sets `fx`, `fy`, `cx`, `cy` (pixels) and `distortion` (OpenCV order k1, k2, p1, p2[, k3, ...]);
    any intrinsic left None keeps its ideal value, and once `fx` is set `hfov_deg` no longer
    affects the geometry. Every field is a plain number or tuple, so `CameraModel(**asdict(cam))`
    (and the same through JSON, where the tuple becomes a list) rebuilds an equal model.
    """

    width: int = 640
    height: int = 480
    hfov_deg: float = 80.0
    mount_pitch_deg: float = -45.0
    gimbal: bool = True  # roll/pitch stabilised: the camera sees only vehicle yaw plus pitch
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    distortion: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        # a recording's JSON gives the coefficients back as a list; a tuple keeps the model hashable
        object.__setattr__(self, "distortion", tuple(float(k) for k in self.distortion))
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value <= 0:
                raise CameraError(f"camera {name} must be a positive whole number of pixels, not {value!r}")
            object.__setattr__(self, name, int(value))  # numpy integers would not survive a JSON recording
        if not _finite(self.hfov_deg) or not 0.0 < self.hfov_deg < 180.0:
            raise CameraError(f"camera hfov_deg must be between 0 and 180 degrees, not {self.hfov_deg!r}")
        if not _finite(self.mount_pitch_deg) or not -90.0 <= self.mount_pitch_deg <= 90.0:
            raise CameraError("camera mount_pitch_deg must be between -90 and 90 degrees, "
                              f"not {self.mount_pitch_deg!r}")
        for name in ("fx", "fy"):
            value = getattr(self, name)
            if value is not None and (not _finite(value) or value <= 0.0):
                raise CameraError(f"camera focal length {name} must be a positive number of pixels, not {value!r}")
        for name in ("cx", "cy"):
            value = getattr(self, name)
            if value is not None and not _finite(value):
                raise CameraError(f"camera principal point {name} must be a finite number of pixels, not {value!r}")
        for name in ("hfov_deg", "mount_pitch_deg", "fx", "fy", "cx", "cy"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, float(getattr(self, name)))
        if len(self.distortion) not in DISTORTION_LENGTHS:
            raise CameraError(f"camera distortion has {len(self.distortion)} coefficients; OpenCV's model takes "
                              f"{', '.join(map(str, DISTORTION_LENGTHS[1:]))} (k1, k2, p1, p2[, k3, ...]) or none")
        if not all(math.isfinite(k) for k in self.distortion):
            raise CameraError(f"camera distortion coefficients must be finite, not {self.distortion}")

    @property
    def focal_x(self) -> float:
        """fx in pixels: the calibrated one, or the ideal one from hfov_deg and the width."""
        if self.fx is not None:
            return float(self.fx)
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def focal_y(self) -> float:
        """fy in pixels: the calibrated one, or fx (square pixels)."""
        return float(self.fy) if self.fy is not None else self.focal_x

    @property
    def principal_point(self) -> tuple[float, float]:
        """(cx, cy) in pixels: the calibrated one, or the image centre."""
        return (float(self.cx) if self.cx is not None else self.width / 2,
                float(self.cy) if self.cy is not None else self.height / 2)

    def camera_matrix(self) -> np.ndarray:
        """The 3x3 intrinsic matrix K, as OpenCV's functions take it."""
        cx, cy = self.principal_point
        return np.array([[self.focal_x, 0.0, cx], [0.0, self.focal_y, cy], [0.0, 0.0, 1.0]])

    def check_frame(self, image_shape: tuple[int, ...]) -> None:
        """Raise CameraError when a frame (its numpy shape: rows, columns[, channels]) is not the size
        the model describes: intrinsics calibrated at one resolution put every ground point in the
        wrong place at another."""
        if len(image_shape) < 2:
            raise CameraError(f"a camera frame needs rows and columns, got an array of shape {tuple(image_shape)}")
        rows, cols = int(image_shape[0]), int(image_shape[1])
        if (cols, rows) != (self.width, self.height):
            raise CameraError(f"the camera frames are {cols}x{rows} pixels but the camera model is "
                              f"{self.width}x{self.height}: use a calibration made at the stream's "
                              f"resolution (or set the stream to the calibrated one)")

    def rotation(self, roll: float, pitch: float, yaw: float, gimbal_pitch_deg: float | None = None,
                 camera_attitude: tuple[float, float, float] | None = None) -> np.ndarray:
        """R_ned_from_camera: from `camera_attitude` (a reported gimbal's earth-frame roll, pitch, yaw)
        when given, else from the vehicle attitude and the fixed mount."""
        if camera_attitude is not None:
            return camera_rotation_ned(*camera_attitude)
        cam_pitch = gimbal_pitch_deg if (self.gimbal and gimbal_pitch_deg is not None) else self.mount_pitch_deg
        mount = rotation_ned_from_body(0.0, math.radians(cam_pitch), 0.0)
        body = rotation_ned_from_body(0.0, 0.0, yaw) if self.gimbal else rotation_ned_from_body(roll, pitch, yaw)
        return body @ mount @ CAM_IN_BODY

    def ray_camera(self, u: float, v: float) -> np.ndarray:
        """The pixel's ray in camera axes as (x, y, 1): undistorted by OpenCV when the model has
        distortion coefficients, the plain pinhole inverse otherwise."""
        cx, cy = self.principal_point
        if not any(self.distortion):
            return np.array([(u - cx) / self.focal_x, (v - cy) / self.focal_y, 1.0])
        pixel = np.array([[[u, v]]], dtype=np.float64)
        x, y = _undistort_points(pixel, self.camera_matrix(), np.array(self.distortion, dtype=np.float64))[0, 0]
        return np.array([float(x), float(y), 1.0])

    def ray_ned(self, u: float, v: float, roll: float, pitch: float, yaw: float,
                gimbal_pitch_deg: float | None = None,
                camera_attitude: tuple[float, float, float] | None = None) -> np.ndarray:
        """The unit ray in NED through pixel (u, v) at the given vehicle (or camera) attitude."""
        ray = self.rotation(roll, pitch, yaw, gimbal_pitch_deg, camera_attitude) @ self.ray_camera(u, v)
        return ray / np.linalg.norm(ray)

    def ground_point(self, u: float, v: float, vehicle_ned: np.ndarray, roll: float, pitch: float, yaw: float,
                     ground_down: float = 0.0, gimbal_pitch_deg: float | None = None,
                     camera_attitude: tuple[float, float, float] | None = None) -> np.ndarray | None:
        """(north, east) where the pixel's ray meets the ground, or None at or above the horizon.
        `camera_attitude`: a reported gimbal's earth-frame attitude, which replaces the vehicle's
        attitude and the fixed mount."""
        ray = self.ray_ned(u, v, roll, pitch, yaw, gimbal_pitch_deg, camera_attitude)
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
