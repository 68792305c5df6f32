"""Deterministic synthetic tracking sequences: a textured target moving over a textured
background with turns, scale and appearance change, a look-alike distractor, a partial
occluder, motion blur and sensor noise.

A "near" distractor (training only) shadows the target at one to two and a half target sizes
and looks like it without being identical: the free distractor rarely enters the search region,
so without these the network sees few of the side-by-side look-alikes it fails on in flight.

Self-contained, and small on purpose: it predates sim_bridge's renderer (rendered.py draws
sequences with that renderer) and does not import it. The trajectory of a sequence is
computed up front (cheap); frames are rendered on demand, each
from its own seed, so frame k of sequence s is the same whoever asks and in whatever order.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from .base import SequenceAnnotation, SequenceDataset


def _texture(rng: np.random.Generator, height: int, width: int, scale: int) -> np.ndarray:
    """Smooth colour noise: random values at a coarse grid, resized up bicubically."""
    coarse = rng.integers(0, 256, size=(max(height // scale, 2), max(width // scale, 2), 3), dtype=np.uint8)
    return cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)


def _target_patch(rng: np.random.Generator, size: int = 64) -> np.ndarray:
    patch = _texture(rng, size, size, 8)
    colour = rng.integers(40, 256, size=3)
    patch = (0.5 * patch + 0.5 * colour).astype(np.uint8)
    cv2.circle(patch, (size // 2, size // 2), size // 4, tuple(int(c) for c in (255 - colour)), -1)
    return patch


def _paste(frame: np.ndarray, patch: np.ndarray, x: float, y: float, w: float, h: float) -> None:
    """Paste `patch` resized to (w, h) at (x, y), cut at the frame border."""
    wi, hi = max(int(round(w)), 1), max(int(round(h)), 1)
    resized = cv2.resize(patch, (wi, hi), interpolation=cv2.INTER_LINEAR)
    xi, yi = int(round(x)), int(round(y))
    fx0, fy0 = max(xi, 0), max(yi, 0)
    fx1, fy1 = min(xi + wi, frame.shape[1]), min(yi + hi, frame.shape[0])
    if fx1 <= fx0 or fy1 <= fy0:
        return
    frame[fy0:fy1, fx0:fx1] = resized[fy0 - yi:fy1 - yi, fx0 - xi:fx1 - xi]


@dataclass(frozen=True)
class SyntheticSequence:
    seed: int
    frames: int = 60
    width: int = 320
    height: int = 240
    distractor: bool = True
    occluder: bool = True
    near_distractor: bool = False

    @cached_property
    def _scene(self) -> dict:
        rng = np.random.default_rng([self.seed, 0])
        w, h = self.width, self.height
        scene = {
            "background": _texture(rng, h, w, int(rng.integers(8, 32))),
            "patch": _target_patch(rng),
            "patch_b": _target_patch(rng),  # the target's appearance drifts towards this one
            "distractor_patch": None,
            "base_size": rng.uniform(0.08, 0.2, size=2) * min(w, h),
            "scale_rate": rng.uniform(-0.006, 0.006),
            "occluder_x": rng.uniform(0.2, 0.8) * w,
            "occluder_w": rng.uniform(6, 16),
            "blur": rng.uniform() < 0.3,
        }
        scene["distractor_patch"] = np.roll(scene["patch"], 1, axis=2) if rng.uniform() < 0.5 else scene["patch"]
        # Trajectory: smooth motion with turns that bounces off the frame edges.
        centre = np.array([rng.uniform(0.25, 0.75) * w, rng.uniform(0.25, 0.75) * h])
        velocity = rng.uniform(-3.0, 3.0, size=2)
        turn = rng.uniform(-0.04, 0.04)
        d_pos = np.array([rng.uniform(0, w), rng.uniform(0, h)])
        d_vel = rng.uniform(-2.0, 2.0, size=2)
        centres, sizes, distractors = [], [], []
        for i in range(self.frames):
            scale = float(np.clip(1.0 + scene["scale_rate"] * i, 0.5, 1.8))
            size = scene["base_size"] * scale
            centres.append(centre.copy())
            sizes.append(size)
            distractors.append(np.mod(d_pos + d_vel * i, [w, h]))
            c, s = np.cos(turn), np.sin(turn)
            velocity = np.array([c * velocity[0] - s * velocity[1], s * velocity[0] + c * velocity[1]])
            centre = centre + velocity
            for axis, limit in ((0, w), (1, h)):
                half = size[axis] / 2
                if not (half <= centre[axis] <= limit - half):
                    velocity[axis] = -velocity[axis]
                    centre[axis] = float(np.clip(centre[axis], half, limit - half))
        scene.update(centres=np.array(centres), sizes=np.array(sizes), distractors=np.array(distractors))
        if self.near_distractor:
            self._shadow_target(scene)
        return scene

    def _shadow_target(self, scene: dict) -> None:
        """Replace the free distractor by a look-alike orbiting close to the target. Its draws come
        from their own stream, so sequences without one are unchanged."""
        rng = np.random.default_rng([self.seed, 2])
        similarity = rng.uniform(0.5, 0.8)
        scene["distractor_patch"] = cv2.addWeighted(scene["patch"], similarity, _target_patch(rng),
                                                    1.0 - similarity, 0.0)
        i = np.arange(self.frames)
        angle = rng.uniform(0, 2 * np.pi) + rng.choice([-1, 1]) * rng.uniform(0.01, 0.06) * i
        radius = rng.uniform(1.0, 2.5) + 0.3 * np.sin(rng.uniform(0.05, 0.15) * i)
        reach = radius * scene["sizes"].mean(axis=1)
        offset = np.stack([np.cos(angle), np.sin(angle)], axis=1) * reach[:, None]
        scene["distractors"] = scene["centres"] + offset

    @cached_property
    def boxes(self) -> np.ndarray:
        """[N, 4] x, y, w, h of the target's extent inside the frame."""
        sc = self._scene
        lo = np.maximum(sc["centres"] - sc["sizes"] / 2, 0.0)
        hi = np.minimum(sc["centres"] + sc["sizes"] / 2, [self.width, self.height])
        return np.concatenate([lo, np.maximum(hi - lo, 1.0)], axis=1)

    def frame(self, index: int) -> np.ndarray:
        sc = self._scene
        rng = np.random.default_rng([self.seed, 1, index])
        frame = sc["background"].copy()
        w, h = sc["sizes"][index]
        if self.distractor:
            dx, dy = sc["distractors"][index]
            _paste(frame, sc["distractor_patch"], dx - w / 2, dy - h / 2, w, h)
        mix = index / max(self.frames - 1, 1)
        patch = cv2.addWeighted(sc["patch"], 1.0 - 0.5 * mix, sc["patch_b"], 0.5 * mix, 0.0)
        cx, cy = sc["centres"][index]
        _paste(frame, patch, cx - w / 2, cy - h / 2, w, h)
        if self.occluder:
            x0 = int(sc["occluder_x"])
            cv2.rectangle(frame, (x0, 0), (x0 + int(sc["occluder_w"]), self.height), (30, 30, 30), -1)
        if sc["blur"]:
            frame = cv2.blur(frame, (3, 3))
        noise = rng.normal(0.0, 4.0, size=frame.shape)
        return np.clip(frame + noise, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class SyntheticClip:
    frames: list[np.ndarray]  # [H, W, 3] uint8 RGB
    boxes: np.ndarray  # [N, 4] x, y, w, h (0-based pixels)
    seed: int


def make_clip(seed: int, frames: int = 60, width: int = 320, height: int = 240,
              distractor: bool = True, occluder: bool = True) -> SyntheticClip:
    """A whole clip in memory (for demos and tests)."""
    seq = SyntheticSequence(seed, frames, width, height, distractor, occluder)
    return SyntheticClip([seq.frame(i) for i in range(frames)], seq.boxes.copy(), seed)


class SyntheticDataset(SequenceDataset):
    """`count` sequences with seeds first_seed .. first_seed + count - 1."""

    name = "synthetic"

    def __init__(self, count: int = 1000, first_seed: int = 0, frames: int = 60, width: int = 320,
                 height: int = 240, near_distractor: float = 0.0) -> None:
        super().__init__(cache_size=64)
        if count < 1 or frames < 2:
            raise ValueError("a synthetic dataset needs count >= 1 and frames >= 2")
        if not 0.0 <= near_distractor <= 1.0:
            raise ValueError(f"near_distractor is a fraction of sequences in [0, 1], got {near_distractor}")
        self.count, self.first_seed, self.near_distractor = count, first_seed, near_distractor
        self.frames, self.width, self.height = frames, width, height
        self._sequence = functools.lru_cache(maxsize=64)(self._make_sequence)

    def _make_sequence(self, index: int) -> SyntheticSequence:
        seed = self.first_seed + index
        near = bool(np.random.default_rng([seed, 3]).uniform() < self.near_distractor)
        return SyntheticSequence(seed, self.frames, self.width, self.height, near_distractor=near)

    def __len__(self) -> int:
        return self.count

    def sequence_name(self, index: int) -> str:
        return f"synthetic_{self.first_seed + index:06d}"

    def _load_annotation(self, index: int) -> SequenceAnnotation:
        boxes = self._sequence(index).boxes
        return SequenceAnnotation(boxes, np.ones(len(boxes), dtype=bool))

    def frame(self, index: int, frame_id: int) -> np.ndarray:
        return self._sequence(index).frame(frame_id)
