"""A real camera's geometry from its calibration file, or the ideal camera from a field of view.

Two file kinds are read, told apart by their content rather than their name:

* the YAML (or XML/JSON) that `cv2.FileStorage` writes after `cv2.calibrateCamera`, as OpenCV's
  calibration samples save it: `image_width`, `image_height`, `camera_matrix` and
  `distortion_coefficients` (`!!opencv-matrix` nodes). It is read with cv2.FileStorage itself,
  which knows its own matrix tags; PyYAML does not.
* a ROS `camera_info` YAML (what camera_calibration / camera_calibration_parsers write):
  `image_width`, `image_height`, `camera_matrix: {rows, cols, data}`, `distortion_model` and
  `distortion_coefficients: {data}`. This is plain YAML, read with PyYAML: cv2.FileStorage opens
  it too but cannot turn its untyped `{rows, cols, data}` maps into matrices.

The raw (distorted) image's intrinsics are used, `camera_matrix` and the coefficients, since the
tracker sees unrectified frames; a ROS file's rectification and projection matrices are ignored.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from tracker.errors import yaml_problem

from .geometry import DISTORTION_LENGTHS, CameraError, CameraModel

# the marker every cv2.FileStorage matrix carries: `!!opencv-matrix` in YAML, type_id="opencv-matrix" in XML/JSON
_OPENCV_MATRIX_TAG = "opencv-matrix"
# ROS distortion models that are OpenCV's own coefficient order (what cv2.undistortPoints takes)
_ROS_OPENCV_MODELS = ("plumb_bob", "rational_polynomial")


class CalibrationFileError(CameraError):
    """A camera calibration file that cannot be read or does not describe a usable camera."""

    def __init__(self, path: str | Path, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"camera calibration {self.path}: {problem}")


def load_camera(path: str | Path, mount_pitch_deg: float = -45.0, gimbal: bool = True) -> CameraModel:
    """The CameraModel of a calibration file (OpenCV FileStorage or ROS camera_info), mounted at
    `mount_pitch_deg` (below the horizon is negative), on a roll/pitch gimbal or fixed to the body.

    Raises CalibrationFileError, naming the file and what is wrong with it, for a missing or
    unreadable file, a missing node, a camera matrix that is not a 3x3 pinhole matrix, a
    non-positive or non-finite focal length, unusable distortion or a missing image size.
    """
    if not _is_number(mount_pitch_deg) or not -90.0 <= mount_pitch_deg <= 90.0:
        raise CameraError("the mount pitch must be between -90 and 90 degrees (below the horizon is negative), "
                          f"not {mount_pitch_deg!r}")
    path = Path(path)
    if not path.is_file():
        raise CalibrationFileError(path, "no such file" if not path.exists() else "not a file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CalibrationFileError(path, f"cannot be read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is None or "\0" in text:
        raise CalibrationFileError(path, "not a text file: a YAML (or OpenCV XML/JSON) calibration is expected")
    if not text.strip():
        raise CalibrationFileError(path, "the file is empty")
    if _OPENCV_MATRIX_TAG in text:
        width, height, matrix, distortion = _read_opencv(path)
    else:
        width, height, matrix, distortion = _read_ros(path, text)
    return _camera(path, width, height, matrix, distortion, mount_pitch_deg, gimbal)


def camera_from_options(hfov_deg: float, mount_pitch_deg: float, width: int, height: int,
                        gimbal: bool = True) -> CameraModel:
    """The ideal camera of a horizontal field of view (square pixels, centred principal point, no
    distortion): the quick setup when no calibration file exists. Raises CameraError, naming the
    option, for a value the geometry cannot use."""
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise CameraError(f"the camera {name} must be a positive whole number of pixels, not {value!r}")
    if not _is_number(hfov_deg) or not 0.0 < hfov_deg < 180.0:
        raise CameraError(f"--hfov must be a horizontal field of view between 0 and 180 degrees, not {hfov_deg!r}")
    if not _is_number(mount_pitch_deg) or not -90.0 <= mount_pitch_deg <= 90.0:
        raise CameraError("--mount-pitch must be between -90 and 90 degrees (below the horizon is negative), "
                          f"not {mount_pitch_deg!r}")
    return CameraModel(width, height, float(hfov_deg), float(mount_pitch_deg), gimbal)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _read_opencv(path: Path) -> tuple[Any, Any, np.ndarray | None, np.ndarray | None]:
    """(width, height, camera matrix, distortion) of a cv2.FileStorage file; None where a node is absent."""
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # a parse error surfaces as SystemError wrapping cv2.error
        cause = exc.__cause__ if isinstance(exc, SystemError) and exc.__cause__ is not None else exc
        raise CalibrationFileError(path, f"not a readable OpenCV FileStorage file ({_cv_message(cause)})") from None
    try:
        if not storage.isOpened():
            raise CalibrationFileError(path, "OpenCV cannot open it as a FileStorage file")
        fisheye = storage.getNode("fisheye_model")
        if not fisheye.empty() and fisheye.isInt() and fisheye.real() != 0:
            raise CalibrationFileError(path, "it is a fisheye calibration (cv2.fisheye); only OpenCV's "
                                             "standard pinhole distortion model is supported")

        def scalar(name: str) -> Any:
            node = storage.getNode(name)
            if node.empty():
                return None
            if not (node.isInt() or node.isReal()):
                raise CalibrationFileError(path, f"{name} is not a number")
            return node.real()

        def matrix(name: str) -> np.ndarray | None:
            node = storage.getNode(name)
            if node.empty():
                return None
            try:
                value = node.mat()
            except (cv2.error, SystemError):
                value = None
            if value is None:
                raise CalibrationFileError(path, f"{name} is not an OpenCV matrix (an !!opencv-matrix node "
                                                 "with rows, cols, dt and data)")
            return np.asarray(value, dtype=np.float64)

        return scalar("image_width"), scalar("image_height"), matrix("camera_matrix"), \
            matrix("distortion_coefficients")
    finally:
        storage.release()


def _cv_message(exc: BaseException) -> str:
    text = str(exc).strip()
    # "OpenCV(x) /path/file.cpp:123: error: (-212:Parsing error) what in function 'where'" -> what it says
    return text.split("error: ", 1)[-1] if "error: " in text else text


def _read_ros(path: Path, text: str) -> tuple[Any, Any, np.ndarray | None, np.ndarray | None]:
    """(width, height, camera matrix, distortion) of a ROS camera_info YAML; None where a key is absent."""
    if text.lstrip().startswith("%YAML:"):
        # the old OpenCV header form, which PyYAML's directive parser rejects; harmless to drop
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationFileError(path, f"not valid YAML ({yaml_problem(exc)})") from None
    if not isinstance(data, dict):
        raise CalibrationFileError(path, "not a calibration: expected a YAML mapping with image_width, "
                                         "image_height, camera_matrix and distortion_coefficients")
    model = data.get("distortion_model")
    if model is not None and model not in _ROS_OPENCV_MODELS:
        raise CalibrationFileError(path, f"distortion_model {model!r} is not supported (only "
                                         f"{' and '.join(_ROS_OPENCV_MODELS)}, OpenCV's pinhole models)")

    def matrix(name: str) -> np.ndarray | None:
        if name not in data:
            return None
        node = data[name]
        if isinstance(node, dict):
            if "data" not in node:
                raise CalibrationFileError(path, f"{name} has no data list")
            node = node["data"]
        if node is None:
            node = []
        if not isinstance(node, list):
            raise CalibrationFileError(path, f"{name} must be a {{rows, cols, data}} map or a list of numbers")
        values = [row for item in node for row in (item if isinstance(item, list) else [item])]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            raise CalibrationFileError(path, f"{name} holds something that is not a number")
        array = np.asarray(values, dtype=np.float64)
        rows, cols = (data[name].get("rows"), data[name].get("cols")) if isinstance(data[name], dict) else (None, None)
        if isinstance(rows, int) and isinstance(cols, int):
            if rows * cols != array.size:
                raise CalibrationFileError(path, f"{name} says {rows}x{cols} but holds {array.size} numbers")
            return array.reshape(rows, cols)
        return array

    return data.get("image_width"), data.get("image_height"), matrix("camera_matrix"), \
        matrix("distortion_coefficients")


def _camera(path: Path, width: Any, height: Any, matrix: np.ndarray | None, distortion: np.ndarray | None,
            mount_pitch_deg: float, gimbal: bool) -> CameraModel:
    """Check what a file gave and build the model; every problem names the file."""
    for name, value in (("image_width", width), ("image_height", height)):
        if value is None:
            raise CalibrationFileError(path, f"no {name}: the calibrated image size is needed to check "
                                             "frames against it")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or value != int(value) or value <= 0:
            raise CalibrationFileError(path, f"{name} must be a positive whole number of pixels, not {value!r}")
    width, height = int(width), int(height)
    if matrix is None:
        raise CalibrationFileError(path, "no camera_matrix")
    if matrix.size == 9 and matrix.ndim == 1:
        matrix = matrix.reshape(3, 3)
    if matrix.shape != (3, 3):
        raise CalibrationFileError(path, f"camera_matrix must be 3x3, not {'x'.join(map(str, matrix.shape))}")
    if not np.isfinite(matrix).all():
        raise CalibrationFileError(path, "camera_matrix holds NaN or infinite values")
    fx, fy, cx, cy = (float(matrix[0, 0]), float(matrix[1, 1]), float(matrix[0, 2]), float(matrix[1, 2]))
    if fx <= 0.0 or fy <= 0.0:
        raise CalibrationFileError(path, f"the focal lengths must be positive (fx {fx:g}, fy {fy:g} pixels)")
    if abs(matrix[0, 1]) > 1e-9 * fx or matrix[1, 0] != 0.0 or not np.allclose(matrix[2], [0.0, 0.0, 1.0]):
        raise CalibrationFileError(path, "camera_matrix is not a pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] "
                                         "(skew is not supported)")
    if not (0.0 < cx < width and 0.0 < cy < height):
        raise CalibrationFileError(path, f"the principal point ({cx:g}, {cy:g}) lies outside the {width}x{height} "
                                         "image: was it calibrated at another resolution?")
    if distortion is None:
        raise CalibrationFileError(path, "no distortion_coefficients (write zeros for a lens without distortion)")
    coefficients = distortion.ravel()
    if coefficients.size not in DISTORTION_LENGTHS:
        lengths = ", ".join(map(str, DISTORTION_LENGTHS[1:]))
        raise CalibrationFileError(path, f"distortion_coefficients has {coefficients.size} values; OpenCV's model "
                                         f"takes {lengths} (k1, k2, p1, p2[, k3, ...])")
    if not np.isfinite(coefficients).all():
        raise CalibrationFileError(path, "distortion_coefficients holds NaN or infinite values")
    # hfov_deg no longer drives the geometry once fx is set; keep it the calibrated lens's value so
    # that what a recording or a status line shows is true
    hfov_deg = math.degrees(2.0 * math.atan(width / (2.0 * fx)))
    try:
        return CameraModel(width, height, hfov_deg, mount_pitch_deg, gimbal, fx=fx, fy=fy, cx=cx, cy=cy,
                           distortion=tuple(float(k) for k in coefficients))
    except CameraError as exc:
        raise CalibrationFileError(path, str(exc)) from None
