"""The simulated camera: a pinhole on a fixed mount or a pitch gimbal, or on a reported gimbal's
orientation (`Pose.camera_attitude`), rendering the world from the vehicle pose with ground-truth
target box and visibility.

Camera axes: x right, y down, z forward (OpenCV). The ground (down = 0) is drawn with one
perspective warp of a tiled texture; objects are flat quads on the ground; tree canopies and
the bridge deck are drawn above them at their height, so they occlude the target.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from .world import World

SKY = (170, 200, 235)


@dataclass(frozen=True)
class CameraConfig:
    width: int = 640
    height: int = 480
    hfov_deg: float = 80.0
    mount_pitch_deg: float = -45.0  # below the horizon is negative
    gimbal: bool = True  # True: roll/pitch stabilised (only vehicle yaw + mount pitch); False: fixed to the body
    noise_sigma: float = 3.0
    motion_blur: bool = True
    exposure_s: float = 0.01

    @property
    def fx(self) -> float:
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    def intrinsics(self) -> np.ndarray:
        f = self.fx
        return np.array([[f, 0, self.width / 2], [0, f, self.height / 2], [0, 0, 1.0]])


@dataclass
class Pose:
    """Vehicle pose in local NED at a time (seconds on the autopilot's boot clock)."""

    time_s: float
    position_ned: np.ndarray
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    velocity_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rate: float = 0.0
    gimbal_pitch_deg: float | None = None  # commanded gimbal pitch, when a gimbal is used
    # the camera's own earth-frame (roll, pitch, yaw), radians, from a gimbal that reports it: replaces
    # the vehicle attitude and the mount (None: CameraConfig's mount)
    camera_attitude: tuple[float, float, float] | None = None


@dataclass
class Truth:
    box: tuple[float, float, float, float] | None  # x, y, w, h pixels of the visible target extent (clipped)
    visibility: float  # fraction of the target's projected area that is not occluded and inside the frame
    in_view: bool  # inside the field of view, occluded or not
    target_ned: tuple[float, float]
    target_velocity_ned: tuple[float, float]
    distractor_boxes: list[tuple[float, float, float, float]]


@dataclass
class RenderedFrame:
    image: np.ndarray  # [H, W, 3] uint8 RGB
    truth: Truth
    pose: Pose


def rotation_ned_from_body(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                     [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                     [-sp, sr * cp, cr * cp]])


# Camera (x right, y down, z forward) expressed in body axes (x forward, y right, z down), level mount.
CAM_IN_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


class Camera:
    def __init__(self, world: World, config: CameraConfig | None = None, seed: int = 0) -> None:
        self.world = world
        self.cfg = config or CameraConfig()
        self.K = self.cfg.intrinsics()
        self.K_inv = np.linalg.inv(self.K)
        self._noise_seed = seed
        h, w = self.cfg.height, self.cfg.width
        res = world.config.ground_extent_m / world.config.ground_px
        half = world.config.ground_extent_m / 2
        # texture pixel (col, row) -> ground (north, east): north = half - row*res, east = col*res - half
        self._tex_to_ground = np.array([[0.0, -res, half], [res, 0.0, -half], [0.0, 0.0, 1.0]])
        self._u, self._v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        self.frame_index = 0

    @functools.cached_property
    def _noise(self) -> list[np.ndarray]:
        """A bank of noise frames, picked per frame: realistic sensor noise without per-frame
        sampling cost. Built on the first rendered image, so that `truth` alone never pays for it."""
        rng = np.random.default_rng([self._noise_seed, 11])
        h, w = self.cfg.height, self.cfg.width
        return [rng.normal(0, self.cfg.noise_sigma, size=(h, w, 3)).astype(np.int16) for _ in range(6)]

    # -- geometry ----------------------------------------------------------------------------
    def camera_rotation(self, pose: Pose) -> np.ndarray:
        """R_ned_from_cam for the pose: a reported gimbal's orientation, else the mount (gimbal: yaw
        only plus mount/gimbal pitch)."""
        if pose.camera_attitude is not None:
            return rotation_ned_from_body(*pose.camera_attitude) @ CAM_IN_BODY
        pitch_deg = pose.gimbal_pitch_deg if (self.cfg.gimbal and pose.gimbal_pitch_deg is not None) \
            else self.cfg.mount_pitch_deg
        mount = rotation_ned_from_body(0.0, math.radians(pitch_deg), 0.0)
        body = rotation_ned_from_body(0.0, 0.0, pose.yaw) if self.cfg.gimbal \
            else rotation_ned_from_body(pose.roll, pose.pitch, pose.yaw)
        return body @ mount @ CAM_IN_BODY

    def project(self, points_ned: np.ndarray, pose: Pose, R: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """[N, 3] NED -> ([N, 2] pixels, [N] depth along the optical axis)."""
        R = self.camera_rotation(pose) if R is None else R
        cam = (points_ned - pose.position_ned) @ R  # = R^T (p - c) row-wise
        depth = cam[:, 2]
        pix = (cam @ self.K.T)
        with np.errstate(divide="ignore", invalid="ignore"):
            pix = pix[:, :2] / pix[:, 2:3]
        return pix, depth

    def ground_homography(self, pose: Pose, R: np.ndarray) -> np.ndarray:
        """Homography from ground (north, east, 1) to image pixels."""
        Rt = R.T
        t = -Rt @ pose.position_ned
        return self.K @ np.column_stack([Rt[:, 0], Rt[:, 1], t])

    # -- rendering ---------------------------------------------------------------------------
    def render(self, pose: Pose) -> RenderedFrame:
        cfg, world = self.cfg, self.world
        t = pose.time_s
        R = self.camera_rotation(pose)
        H_ground = self.ground_homography(pose, R)
        image = cv2.warpPerspective(world.ground, H_ground @ self._tex_to_ground, (cfg.width, cfg.height),
                                    flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        # sky where the pixel ray does not go down: the "down" component is linear in (u, v)
        a, b, c = (R @ self.K_inv)[2]
        sky = (a * self._u + b * self._v + c) <= 1e-3
        if sky.any():
            image[sky] = SKY

        target_mask = np.zeros((cfg.height, cfg.width), np.uint8)
        distractor_boxes = []
        for obj in world.distractors:
            box = self._draw_object(image, obj, t, pose, R, None)
            if box is not None:
                distractor_boxes.append(box)
        self._draw_object(image, world.target, t, pose, R, target_mask)
        full_area = int(np.count_nonzero(target_mask))
        target_mask &= cv2.bitwise_not(self._occlusion(pose, R, image))

        brightness = world.brightness(t)
        if brightness != 1.0:
            image = cv2.convertScaleAbs(image, alpha=brightness)
        if cfg.motion_blur:
            image = self._motion_blur(image, pose)
        noise = self._noise[self.frame_index % len(self._noise)]
        image = np.clip(image.astype(np.int16) + noise, 0, 255).astype(np.uint8)
        self.frame_index += 1
        return RenderedFrame(image, self._truth(t, pose, R, target_mask, full_area, distractor_boxes), pose)

    def truth(self, pose: Pose) -> Truth:
        """What `render(pose).truth` is, without drawing the image: the same quads and occluder masks
        through the same code, at a fraction of the cost. Training data need every frame's truth (to
        know where the target is visible) but only the few frames a sample uses as images."""
        cfg, world = self.cfg, self.world
        t = pose.time_s
        R = self.camera_rotation(pose)
        distractor_boxes = []
        for obj in world.distractors:
            placed = self._object_quad(obj, t, pose, R)
            if placed is not None:
                cx0, cy0, _, quad = placed
                if (box := self._quad_box(cx0, cy0, quad)) is not None:
                    distractor_boxes.append(box)
        target_mask = np.zeros((cfg.height, cfg.width), np.uint8)
        placed = self._object_quad(world.target, t, pose, R)
        if placed is not None:
            cx0, cy0, _, quad = placed
            target_mask[cy0:cy0 + quad.shape[0], cx0:cx0 + quad.shape[1]] |= quad
        full_area = int(np.count_nonzero(target_mask))
        target_mask &= cv2.bitwise_not(self._occlusion(pose, R, None))
        return self._truth(t, pose, R, target_mask, full_area, distractor_boxes)

    def _truth(self, t: float, pose: Pose, R: np.ndarray, visible_mask: np.ndarray, full_area: int,
               distractor_boxes: list[tuple[float, float, float, float]]) -> Truth:
        state = self.world.target.state(t)
        visible_area = int(np.count_nonzero(visible_mask))
        truth_box = None
        if visible_area > 0:
            ys, xs = np.nonzero(visible_mask)
            truth_box = (float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1))
        projected = self._projected_area(self.world.target, t, pose, R)
        visibility = visible_area / projected if projected > 0 else 0.0
        # in view: inside the camera's field of view (occluded or not); visibility says how much is seen
        return Truth(truth_box, float(min(visibility, 1.0)), full_area > 0,
                     (float(state[0]), float(state[1])), (float(state[3]), float(state[4])), distractor_boxes)

    def _object_quad(self, obj, t: float, pose: Pose, R: np.ndarray) -> tuple[int, int, np.ndarray, np.ndarray] | None:
        """Where a ground quad lands in the image: (x0, y0 of its clipped bounding rectangle, its
        corners relative to that corner, its filled mask over the rectangle), or None when it is
        behind the camera or outside the frame."""
        pix, depth = self.project(obj.corners(t), pose, R)
        if (depth <= 0.5).any():
            return None
        x0, y0 = np.floor(pix.min(axis=0)).astype(int)
        x1, y1 = np.ceil(pix.max(axis=0)).astype(int)
        if x1 < 0 or y1 < 0 or x0 >= self.cfg.width or y0 >= self.cfg.height:
            return None
        cx0, cy0 = int(max(x0, 0)), int(max(y0, 0))
        cx1, cy1 = min(x1, self.cfg.width - 1), min(y1, self.cfg.height - 1)
        dst = (pix - [cx0, cy0]).astype(np.float32)
        quad = np.zeros((cy1 - cy0 + 1, cx1 - cx0 + 1), np.uint8)
        cv2.fillConvexPoly(quad, np.round(dst).astype(np.int32), 255)
        return cx0, cy0, dst, quad

    @staticmethod
    def _quad_box(cx0: int, cy0: int, quad: np.ndarray) -> tuple[float, float, float, float] | None:
        ys, xs = np.nonzero(quad)
        if xs.size == 0:
            return None
        return float(xs.min() + cx0), float(ys.min() + cy0), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1)

    def _draw_object(self, image: np.ndarray, obj, t: float, pose: Pose, R: np.ndarray,
                     mask: np.ndarray | None) -> tuple[float, float, float, float] | None:
        placed = self._object_quad(obj, t, pose, R)
        if placed is None:
            return None
        cx0, cy0, dst, quad = placed
        tex = obj.texture
        th, tw = tex.shape[:2]
        # texture corners in the same order as MovingObject.corners: front-left, front-right, back-right, back-left
        src = np.float32([[tw - 1, 0], [tw - 1, th - 1], [0, th - 1], [0, 0]])
        H = cv2.getPerspectiveTransform(src, dst)
        patch = cv2.warpPerspective(tex, H, (quad.shape[1], quad.shape[0]), flags=cv2.INTER_LINEAR)
        roi = image[cy0:cy0 + quad.shape[0], cx0:cx0 + quad.shape[1]]
        roi[quad > 0] = patch[quad > 0]
        if mask is not None:
            mask[cy0:cy0 + quad.shape[0], cx0:cx0 + quad.shape[1]] |= quad
        return self._quad_box(cx0, cy0, quad)

    def _projected_area(self, obj, t: float, pose: Pose, R: np.ndarray) -> float:
        """Area of the target's quad in the image plane, including parts outside the frame."""
        pix, depth = self.project(obj.corners(t), pose, R)
        if (depth <= 0.5).any():
            return 0.0
        return float(abs(cv2.contourArea(pix.astype(np.float32))))

    def _occlusion(self, pose: Pose, R: np.ndarray, image: np.ndarray | None) -> np.ndarray:
        """The mask of what stands above the ground (bridge decks, tree canopies), drawn into
        `image` as well when one is given."""
        occlusion = np.zeros((self.cfg.height, self.cfg.width), np.uint8)
        for bridge in self.world.bridges:
            pix, depth = self.project(bridge.corners(), pose, R)
            if (depth > 0.5).all():
                poly = np.round(pix).astype(np.int32)
                if image is not None:
                    cv2.fillConvexPoly(image, poly, (125, 120, 115))
                    cv2.polylines(image, [poly], True, (80, 80, 80), 2)
                cv2.fillConvexPoly(occlusion, poly, 255)
        centres = np.array([[tr.north, tr.east, -tr.height] for tr in self.world.trees])
        if len(centres):
            pix, depth = self.project(centres, pose, R)
            f = self.cfg.fx
            for tree, (u, v), z in zip(self.world.trees, pix, depth):
                if z <= 0.5:
                    continue
                r = tree.radius * f / z
                if -r < u < self.cfg.width + r and -r < v < self.cfg.height + r and r >= 0.5:
                    centre, radius = (int(round(u)), int(round(v))), max(int(round(r)), 1)
                    if image is not None:
                        cv2.circle(image, centre, radius, tree.colour, -1)
                        cv2.circle(image, (centre[0] - radius // 3, centre[1] - radius // 3), max(radius // 2, 1),
                                   tuple(min(c + 25, 255) for c in tree.colour), -1)
                    cv2.circle(occlusion, centre, radius, 255, -1)
        return occlusion

    def _motion_blur(self, image: np.ndarray, pose: Pose) -> np.ndarray:
        """Blur along the image motion of the ground centre during the exposure (yaw rate and speed)."""
        altitude = max(-float(pose.position_ned[2]), 1.0)
        speed = float(np.hypot(*pose.velocity_ned[:2]))
        pixels = (abs(pose.yaw_rate) * self.cfg.fx + speed * self.cfg.fx / altitude) * self.cfg.exposure_s
        length = int(round(pixels))
        if length < 2:
            return image
        kernel = np.zeros((length, length), np.float32)
        kernel[length // 2, :] = 1.0 / length
        return cv2.filter2D(image, -1, kernel)
