"""Camera geometry from calibration files: OpenCV FileStorage and ROS camera_info YAML, a calibrated
(off-centre, distorted) camera's ground points against an independent cv2.projectPoints, the ideal
default camera unchanged, and a clear error for every bad file."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace

import cv2
import numpy as np
import pytest

from companion.camera_calibration import CalibrationFileError, camera_from_options, load_camera
from companion.geometry import CameraError, CameraModel
from tracker.errors import StatrackError

K = np.array([[900.0, 0.0, 650.0], [0.0, 905.0, 350.0], [0.0, 0.0, 1.0]])
D = np.array([-0.12, 0.03, 0.0012, -0.0008, -0.004])
CALIBRATED = CameraModel(1280, 720, 80.0, -40.0, True, fx=900.0, fy=905.0, cx=650.0, cy=350.0,
                         distortion=tuple(D))

ROS_YAML = """\
image_width: 1280
image_height: 720
camera_name: nose_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [900.0, 0.0, 650.0, 0.0, 905.0, 350.0, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.12, 0.03, 0.0012, -0.0008, -0.004]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [870.0, 0.0, 640.0, 0.0, 0.0, 880.0, 355.0, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


def write_opencv(path, width=1280, height=720, matrix=K, distortion=D.reshape(-1, 1), skip=(), extra=None):
    """A calibration as OpenCV's calibration sample saves it after cv2.calibrateCamera."""
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    nodes = {"calibration_time": "Fri Dec 18 2026", "nframes": 25, "image_width": width, "image_height": height,
             "board_width": 9, "board_height": 6, "square_size": 0.025, "flags": 0,
             "camera_matrix": matrix, "distortion_coefficients": distortion, "avg_reprojection_error": 0.21,
             **(extra or {})}
    for name, value in nodes.items():
        if name not in skip:
            storage.write(name, value)
    storage.release()
    return path


def rotation_ned_from_camera(pitch_deg: float, yaw: float) -> np.ndarray:
    """Camera axes in NED for a gimballed camera, built from its viewing direction alone."""
    p = math.radians(pitch_deg)
    forward = np.array([math.cos(p) * math.cos(yaw), math.cos(p) * math.sin(yaw), -math.sin(p)])
    right = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    down = np.cross(forward, right)
    return np.column_stack([right, down, forward])


def project(ground_ne, vehicle_ned, r_ned_cam, camera_matrix=K, distortion=D):
    """The pixel where a ground point appears, by cv2.projectPoints (the forward model)."""
    r_cam_ned = r_ned_cam.T
    rvec, _ = cv2.Rodrigues(r_cam_ned)
    tvec = -r_cam_ned @ vehicle_ned
    point = np.array([[ground_ne[0], ground_ne[1], 0.0]])
    pixels, _ = cv2.projectPoints(point, rvec, tvec, camera_matrix, distortion)
    return pixels[0, 0]


# ---- the ideal camera is what it was -------------------------------------------------------------

@pytest.mark.parametrize("args, expected", [
    ((320, 240, np.array([0.0, 0.0, -20.0]), 0.0, 0.0, 0.0), (20.0, 0.0)),
    ((100, 400, np.array([5.0, -3.0, -30.0]), 0.1, -0.05, 0.7), (25.489456179458642, -8.284361925086039)),
    ((600, 50, np.array([0.0, 0.0, -10.0]), 0.0, 0.0, -1.2), (30.1056819933893, -20.330384416222355)),
    ((320, 240, np.array([0.0, 0.0, -20.0]), 0.0, 0.0, 0.0, 0.0, -80.0), (3.526539614169301, 0.0)),
])
def test_default_camera_ground_points_unchanged(args, expected):
    # values of the hfov-only model before calibrated intrinsics existed
    assert CameraModel().ground_point(*args) == pytest.approx(expected, abs=1e-9)


def test_body_fixed_default_camera_unchanged():
    body_fixed = CameraModel(640, 480, 80.0, -45.0, False)
    point = body_fixed.ground_point(200, 300, np.array([1.0, 2.0, -15.0]), 0.1, -0.2, 0.3)
    assert point == pytest.approx((9.908634435592152, -2.243451799079347), abs=1e-9)
    ray = CameraModel().ray_ned(10, 20, 0.0, 0.0, 0.3)
    assert ray == pytest.approx((0.9245777645358478, -0.31662911106276315, 0.21190083377254193), abs=1e-12)


def test_default_intrinsics():
    cam = CameraModel()
    assert cam.fx is None and cam.distortion == ()
    assert cam.focal_x == pytest.approx(381.3611496301472) and cam.focal_y == cam.focal_x
    assert cam.principal_point == (320.0, 240.0)
    assert cam.camera_matrix() == pytest.approx(np.array([[cam.focal_x, 0, 320], [0, cam.focal_x, 240], [0, 0, 1]]))
    # the explicit form of the same camera gives the same rays
    explicit = CameraModel(fx=cam.focal_x, fy=cam.focal_x, cx=320.0, cy=240.0, distortion=(0.0,) * 5)
    assert explicit.ray_ned(37, 411, 0.05, -0.1, 1.0) == pytest.approx(cam.ray_ned(37, 411, 0.05, -0.1, 1.0), abs=1e-12)


# ---- a calibrated camera against an independent projection ---------------------------------------

@pytest.mark.parametrize("ground, vehicle, yaw", [
    ((30.0, 4.0), (0.0, 0.0, -25.0), 0.0),
    ((18.0, -22.0), (-2.0, 3.0, -18.0), -0.6),  # towards a corner, where distortion is strongest
    ((-40.0, 35.0), (-10.0, 12.0, -40.0), 2.4),
    ((12.5, 9.0), (0.0, 0.0, -12.0), 0.35),
])
def test_calibrated_ground_point_inverts_project_points(ground, vehicle, yaw):
    vehicle = np.array(vehicle)
    u, v = project(ground, vehicle, rotation_ned_from_camera(CALIBRATED.mount_pitch_deg, yaw))
    assert 0 <= u < 1280 and 0 <= v < 720  # the point is in view
    point = CALIBRATED.ground_point(u, v, vehicle, 0.2, -0.1, yaw)  # a gimbal ignores roll and pitch
    assert point == pytest.approx(ground, abs=0.01)


@pytest.mark.parametrize("ground", [(30.0, 25.0), (40.0, -30.0), (60.0, 40.0)])
def test_wide_angle_lens_corners_to_the_millimetre(ground):
    # strong barrel distortion towards the corners: OpenCV's undistortion has to run to convergence
    # (its default 5 iterations leave these points 1 to 7 cm off)
    matrix, distortion = np.array([[700.0, 0.0, 645.0], [0.0, 702.0, 355.0], [0.0, 0.0, 1.0]]), \
        np.array([-0.38, 0.16, 0.001, -0.0005, -0.03])
    cam = CameraModel(1280, 720, 80.0, -40.0, True, fx=700.0, fy=702.0, cx=645.0, cy=355.0,
                      distortion=tuple(distortion))
    vehicle = np.array([0.0, 0.0, -20.0])
    u, v = project(ground, vehicle, rotation_ned_from_camera(-40.0, 0.0), matrix, distortion)
    assert 0 <= u < 1280 and 0 <= v < 720
    assert cam.ground_point(u, v, vehicle, 0.0, 0.0, 0.0) == pytest.approx(ground, abs=1e-3)


def test_distortion_moves_the_ground_point():
    # the same pixel read without the lens model lands metres away: the coefficients are used
    vehicle = np.array([0.0, 0.0, -25.0])
    u, v = project((18.0, -22.0), vehicle, rotation_ned_from_camera(-40.0, 0.0))
    undistorted = replace(CALIBRATED, distortion=())
    assert np.linalg.norm(undistorted.ground_point(u, v, vehicle, 0, 0, 0) - (18.0, -22.0)) > 0.5
    assert CALIBRATED.ground_point(u, v, vehicle, 0, 0, 0) == pytest.approx((18.0, -22.0), abs=0.01)


def test_body_fixed_calibrated_camera_with_attitude():
    cam = replace(CALIBRATED, gimbal=False)
    vehicle, attitude = np.array([3.0, -4.0, -22.0]), (0.12, -0.2, 0.9)
    for ground in ((16.0, 8.0), (22.0, -8.0), (5.5, 30.0), (32.0, 7.0)):
        u, v = project(ground, vehicle, cam.rotation(*attitude))
        assert 0 <= u < 1280 and 0 <= v < 720
        assert cam.ground_point(u, v, vehicle, *attitude) == pytest.approx(ground, abs=0.01)


def test_principal_point_is_the_optical_axis():
    # the ray through (cx, cy) is the camera's forward axis, not the ray through the image centre
    forward = CALIBRATED.rotation(0, 0, 0.0)[:, 2]
    assert CALIBRATED.ray_ned(650.0, 350.0, 0, 0, 0.0) == pytest.approx(forward, abs=1e-12)
    assert not np.allclose(CALIBRATED.ray_ned(640.0, 360.0, 0, 0, 0.0), forward, atol=1e-3)


# ---- the model as a recording stores it ---------------------------------------------------------

@pytest.mark.parametrize("cam", [CameraModel(), CALIBRATED, CameraModel(1280, 720, 62.0, -30.0, False)])
def test_asdict_round_trip(cam):
    assert CameraModel(**asdict(cam)) == cam
    rebuilt = CameraModel(**json.loads(json.dumps(asdict(cam))))  # a recording's JSON turns the tuple into a list
    assert rebuilt == cam and isinstance(rebuilt.distortion, tuple)
    hash(rebuilt)


def test_old_recordings_rebuild():
    # a run config written before calibrated intrinsics existed holds only the first five fields
    cam = CameraModel(**{"width": 640, "height": 480, "hfov_deg": 80.0, "mount_pitch_deg": -45.0, "gimbal": True})
    assert cam == CameraModel()


def test_positional_construction_unchanged():
    cam = CameraModel(800, 600, 70.0, -30.0, False)
    assert (cam.width, cam.height, cam.hfov_deg, cam.mount_pitch_deg, cam.gimbal) == (800, 600, 70.0, -30.0, False)


@pytest.mark.parametrize("kwargs, words", [
    ({"fx": 0.0}, "fx"), ({"fy": -3.0}, "fy"), ({"fx": float("nan")}, "fx"), ({"cx": float("inf")}, "cx"),
    ({"distortion": (0.1, 0.2, 0.3)}, "3 coefficients"), ({"distortion": (0.1, float("nan"), 0, 0)}, "finite"),
    ({"width": 0}, "width"), ({"height": 480.5}, "height"), ({"hfov_deg": 180.0}, "hfov"),
])
def test_bad_model_values(kwargs, words):
    with pytest.raises(CameraError, match=words):
        CameraModel(**kwargs)


def test_check_frame():
    CALIBRATED.check_frame((720, 1280, 3))
    CALIBRATED.check_frame((720, 1280))
    with pytest.raises(CameraError, match=r"frames are 640x480 .* camera model is 1280x720"):
        CALIBRATED.check_frame((480, 640, 3))
    with pytest.raises(ValueError, match="1280x720"):  # a ValueError for callers that catch those
        CALIBRATED.check_frame((1280, 720, 3))  # transposed: rows first


# ---- loading files --------------------------------------------------------------------------------

def test_load_opencv_file(tmp_path):
    cam = load_camera(write_opencv(tmp_path / "camera.yml"), mount_pitch_deg=-40.0)
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (1280, 720, 900.0, 905.0, 650.0, 350.0)
    assert cam.distortion == pytest.approx(tuple(D))
    assert cam.mount_pitch_deg == -40.0 and cam.gimbal
    assert cam.hfov_deg == pytest.approx(math.degrees(2 * math.atan(640 / 900)))
    assert replace(cam, hfov_deg=80.0) == CALIBRATED


def test_load_opencv_xml_and_row_coefficients(tmp_path):
    cam = load_camera(write_opencv(tmp_path / "camera.xml", distortion=D.reshape(1, -1)), gimbal=False)
    assert cam.distortion == pytest.approx(tuple(D)) and not cam.gimbal


def test_load_opencv_old_header(tmp_path):
    # OpenCV 3/4 wrote `%YAML:1.0`; the matrices are the same
    path = tmp_path / "old.yml"
    path.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
                    "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320.5, 0., 502., 240.5, 0., 0., 1. ]\n"
                    "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
                    "   data: [ -0.05, 0.01, 0., 0., 0. ]\n")
    cam = load_camera(path)
    assert (cam.width, cam.fx, cam.fy, cam.cx, cam.cy) == (640, 500.0, 502.0, 320.5, 240.5)
    assert cam.distortion == (-0.05, 0.01, 0.0, 0.0, 0.0)


def test_load_ros_camera_info(tmp_path):
    path = tmp_path / "camera_info.yaml"
    path.write_text(ROS_YAML)
    cam = load_camera(path, mount_pitch_deg=-40.0)
    # the raw image's camera_matrix, not the rectified projection_matrix
    assert replace(cam, hfov_deg=80.0) == CALIBRATED


def test_ros_and_opencv_files_agree(tmp_path):
    ros = tmp_path / "ros.yaml"
    ros.write_text(ROS_YAML)
    assert load_camera(ros) == load_camera(write_opencv(tmp_path / "cv.yml"))


def test_camera_from_options():
    cam = camera_from_options(62.0, -30.0, 1280, 720)
    assert cam == CameraModel(1280, 720, 62.0, -30.0, True)
    assert cam.focal_x == pytest.approx(640 / math.tan(math.radians(31.0)))
    assert not camera_from_options(62.0, -30.0, 1280, 720, gimbal=False).gimbal
    for args, words in (((0.0, -30.0, 640, 480), "--hfov"), ((200.0, -30.0, 640, 480), "--hfov"),
                        ((60.0, -95.0, 640, 480), "--mount-pitch"), ((60.0, float("nan"), 640, 480), "--mount-pitch"),
                        ((60.0, -30.0, 0, 480), "width"), ((60.0, -30.0, 640, -1), "height")):
        with pytest.raises(CameraError, match=words):
            camera_from_options(*args)


# ---- bad files ------------------------------------------------------------------------------------

def ros_without(key: str) -> str:
    lines, out, skipping = ROS_YAML.splitlines(), [], False
    for line in lines:
        if not line.startswith(" "):
            skipping = line.startswith(key + ":")
        if not skipping:
            out.append(line)
    return "\n".join(out) + "\n"


BAD_ROS = {
    "not_yaml": ("image_width: [1280\n  image_height: : 720\n", "not valid YAML"),
    "not_mapping": ("- 1\n- 2\n", "not a calibration"),
    "no_width": (ros_without("image_width"), "no image_width"),
    "no_height": (ros_without("image_height"), "no image_height"),
    "no_matrix": (ros_without("camera_matrix"), "no camera_matrix"),
    "no_distortion": (ros_without("distortion_coefficients"), "no distortion_coefficients"),
    "matrix_2x3": (ROS_YAML.replace("rows: 3\n  cols: 3\n  data: [900.0, 0.0, 650.0, 0.0, 905.0, 350.0, 0.0, 0.0, 1.0]",
                                    "rows: 2\n  cols: 3\n  data: [900.0, 0.0, 650.0, 0.0, 905.0, 350.0]"),
                   "must be 3x3, not 2x3"),
    "rows_cols_lie": (ROS_YAML.replace("data: [900.0, 0.0, 650.0, 0.0, 905.0, 350.0, 0.0, 0.0, 1.0]",
                                       "data: [900.0, 0.0, 650.0, 0.0, 905.0, 350.0, 0.0, 0.0]"),
                      "says 3x3 but holds 8"),
    "zero_focal": (ROS_YAML.replace("data: [900.0,", "data: [0.0,"), "focal lengths must be positive"),
    "negative_focal": (ROS_YAML.replace("905.0, 350.0", "-905.0, 350.0", 1), "focal lengths must be positive"),
    "nan_matrix": (ROS_YAML.replace("650.0, 0.0, 905.0", ".nan, 0.0, 905.0", 1), "NaN"),
    "nan_distortion": (ROS_YAML.replace("[-0.12, 0.03", "[.nan, 0.03"), "NaN"),
    "text_in_matrix": (ROS_YAML.replace("650.0, 0.0, 905.0", "cx, 0.0, 905.0", 1), "not a number"),
    "fisheye": (ROS_YAML.replace("plumb_bob", "equidistant"), "'equidistant' is not supported"),
    "three_coefficients": (ROS_YAML.replace("[-0.12, 0.03, 0.0012, -0.0008, -0.004]", "[-0.12, 0.03, 0.0012]")
                           .replace("cols: 5", "cols: 3"), "has 3 values"),
    "skew": (ROS_YAML.replace("900.0, 0.0, 650.0", "900.0, 4.0, 650.0", 1), "skew"),
    "principal_point_outside": (ROS_YAML.replace("image_width: 1280", "image_width: 640"), "outside the 640x720"),
    "fractional_width": (ROS_YAML.replace("image_width: 1280", "image_width: 1280.5"), "image_width must be"),
}


@pytest.mark.parametrize("name", sorted(BAD_ROS))
def test_bad_ros_file(tmp_path, name):
    text, words = BAD_ROS[name]
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationFileError, match=words) as info:
        load_camera(path)
    assert str(path) in str(info.value) and info.value.path == path
    assert isinstance(info.value, StatrackError)


@pytest.mark.parametrize("kwargs, words", [
    ({"skip": ("image_width",)}, "no image_width"),
    ({"skip": ("image_height",)}, "no image_height"),
    ({"skip": ("camera_matrix",)}, "no camera_matrix"),
    ({"skip": ("distortion_coefficients",)}, "no distortion_coefficients"),
    ({"matrix": np.eye(4)}, "must be 3x3, not 4x4"),
    ({"matrix": np.array([[-900.0, 0, 650], [0, 905, 350], [0, 0, 1]])}, "focal lengths must be positive"),
    ({"matrix": np.array([[np.nan, 0, 650], [0, 905, 350], [0, 0, 1]])}, "NaN"),
    ({"distortion": np.array([[0.1, np.nan, 0, 0, 0]])}, "NaN"),
    ({"distortion": np.zeros((1, 6))}, "has 6 values"),
    ({"extra": {"fisheye_model": 1}, "distortion": np.zeros((4, 1))}, "fisheye"),
])
def test_bad_opencv_file(tmp_path, kwargs, words):
    path = write_opencv(tmp_path / "camera.yml", **kwargs)
    with pytest.raises(CalibrationFileError, match=words) as info:
        load_camera(path)
    assert str(path) in str(info.value)


def test_opencv_matrix_node_that_is_not_a_matrix(tmp_path):
    path = tmp_path / "camera.yml"
    write_opencv(path, extra={"note": "opencv-matrix"}, skip=("camera_matrix",))
    path.write_text(path.read_text() + "camera_matrix: 900\n")
    with pytest.raises(CalibrationFileError, match="camera_matrix is not an OpenCV matrix"):
        load_camera(path)


def test_broken_opencv_file(tmp_path):
    path = tmp_path / "camera.yml"
    path.write_text("%YAML 1.2\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: [3\n   data: [ 1., 2.\n")
    with pytest.raises(CalibrationFileError, match="not a readable OpenCV FileStorage file") as info:
        load_camera(path)
    assert str(path) in str(info.value)


def test_missing_empty_and_binary_files(tmp_path):
    with pytest.raises(CalibrationFileError, match="no such file") as info:
        load_camera(tmp_path / "absent.yaml")
    assert "absent.yaml" in str(info.value)
    with pytest.raises(CalibrationFileError, match="not a file"):
        load_camera(tmp_path)
    (tmp_path / "empty.yaml").write_text("")
    with pytest.raises(CalibrationFileError, match="empty"):
        load_camera(tmp_path / "empty.yaml")
    (tmp_path / "frame.png").write_bytes(cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    with pytest.raises(CalibrationFileError, match="frame.png: not a text file"):
        load_camera(tmp_path / "frame.png")
    (tmp_path / "notes.txt").write_text("calibrate the camera before flying\n")
    with pytest.raises(CalibrationFileError, match="notes.txt: not a calibration"):
        load_camera(tmp_path / "notes.txt")


def test_bad_mount_pitch_is_not_blamed_on_the_file(tmp_path):
    path = write_opencv(tmp_path / "camera.yml")
    with pytest.raises(CameraError, match="mount pitch") as info:
        load_camera(path, mount_pitch_deg=-120.0)
    assert not isinstance(info.value, CalibrationFileError)
