"""Training and benchmark sequences rendered by sim_bridge's world and camera: a camera flying
after the target the way a follow-me drone does (behind it, at varying distance, height and
pitch, lagging its turns), so the data look like what the companion will see in flight.

Frames where the target is out of view or mostly occluded are marked invisible, so the sampler
skips them and evaluation excludes them. Every sequence is a pure function of its seed; a few
ground textures are shared between sequences because building one is the slow part. Truth
boxes come from the camera's `truth` (the render's masks without the image), since the sampler
needs every frame's box but only a few frames' pixels.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sim_bridge.camera import Camera, CameraConfig, Pose
from sim_bridge.world import PATTERNS, TARGET_KINDS, World, WorldConfig

from .base import SequenceAnnotation, SequenceDataset

MIN_VISIBILITY = 0.4


@dataclass(frozen=True)
class RenderedSequence:
    seed: int
    frames: int = 60
    width: int = 320
    height: int = 240
    fps: float = 10.0
    ground_variants: int = 8

    @cached_property
    def _setup(self) -> tuple[Camera, np.ndarray]:
        rng = np.random.default_rng([self.seed, 21])
        world = World.build(WorldConfig(
            seed=self.seed, duration_s=self.frames / self.fps + 10.0, pattern=str(rng.choice(PATTERNS)),
            target_kind=str(rng.choice(list(TARGET_KINDS), p=[0.6, 0.2, 0.2])),
            cruise_speed=float(rng.uniform(2.0, 9.0)), distractors=int(rng.integers(0, 3)),
            trees=int(rng.integers(10, 60)), bridge=bool(rng.uniform() < 0.3), ground_px=1024,
            ground_seed=self.seed % self.ground_variants))
        camera = Camera(world, CameraConfig(width=self.width, height=self.height,
                                            hfov_deg=float(rng.uniform(60, 90)), noise_sigma=float(rng.uniform(1, 5)),
                                            mount_pitch_deg=-45.0), seed=self.seed)
        # follow geometry drifting slowly: distance behind, height, lateral offset, pitch error
        knots = rng.uniform([12.0, 6.0, -8.0, -8.0], [40.0, 35.0, 8.0, 8.0], size=(4, 4))
        return camera, knots

    def pose(self, index: int) -> Pose:
        camera, knots = self._setup
        t = 2.0 + index / self.fps
        u = index / max(self.frames - 1, 1) * (len(knots) - 1)
        k = min(int(u), len(knots) - 2)
        distance, height, lateral, pitch_error = (1 - (u - k)) * knots[k] + (u - k) * knots[k + 1]
        lagged = camera.world.target.state(max(t - 1.0, 0.0))  # the drone lags the target's turns
        now = camera.world.target.state(t)
        heading = math.atan2(now[1] - lagged[1], now[0] - lagged[0]) if math.hypot(now[0] - lagged[0],
                                                                                      now[1] - lagged[1]) > 0.5 \
            else float(now[2])
        fwd = np.array([math.cos(heading), math.sin(heading)])
        right = np.array([-fwd[1], fwd[0]])
        position = now[:2] - distance * fwd + lateral * right
        look = now[:2] - position
        yaw = math.atan2(look[1], look[0])
        ground_range = float(np.hypot(*look))
        pitch = -math.degrees(math.atan2(height, ground_range)) + pitch_error
        return Pose(t, np.array([position[0], position[1], -height]), yaw=yaw,
                    velocity_ned=np.array([now[3], now[4], 0.0]), gimbal_pitch_deg=pitch)

    def render(self, index: int):
        return self._setup[0].render(self.pose(index))

    @cached_property
    def annotation(self) -> SequenceAnnotation:
        """Truth boxes of every frame (the camera's truth alone: no image is drawn)."""
        boxes = np.full((self.frames, 4), np.nan)
        visible = np.zeros(self.frames, dtype=bool)
        camera = self._setup[0]
        for i in range(self.frames):
            truth = camera.truth(self.pose(i))
            if truth.box is not None:
                boxes[i] = truth.box
                visible[i] = truth.visibility >= MIN_VISIBILITY
        return SequenceAnnotation(boxes, visible)

    def frame(self, index: int) -> np.ndarray:
        camera = self._setup[0]
        camera.frame_index = index  # the noise frame follows the index, not the call order
        return camera.render(self.pose(index)).image


class RenderedDataset(SequenceDataset):
    """`count` rendered sequences with seeds first_seed .. first_seed + count - 1."""

    name = "rendered"

    def __init__(self, count: int = 500, first_seed: int = 0, frames: int = 60, width: int = 320,
                 height: int = 240) -> None:
        # Truth boxes are a few KB per sequence but cost the truth of every frame, so they are kept
        # for all sequences; the sequences themselves (camera noise bank, world) stay in a small LRU.
        super().__init__(cache_size=min(count, 16384))
        if count < 1 or frames < 2:
            raise ValueError("a rendered dataset needs count >= 1 and frames >= 2")
        self.count, self.first_seed, self.frames, self.width, self.height = count, first_seed, frames, width, height
        self._sequence = functools.lru_cache(maxsize=32)(self._make)

    def _make(self, index: int) -> RenderedSequence:
        return RenderedSequence(self.first_seed + index, self.frames, self.width, self.height)

    def __len__(self) -> int:
        return self.count

    def sequence_name(self, index: int) -> str:
        return f"rendered_{self.first_seed + index:06d}"

    def _load_annotation(self, index: int) -> SequenceAnnotation:
        return self._sequence(index).annotation

    def frame(self, index: int, frame_id: int) -> np.ndarray:
        return self._sequence(index).frame(frame_id)
