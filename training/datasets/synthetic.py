"""Small deterministic synthetic tracking clips: a textured target moving over a textured
background, with scale change, a look-alike distractor and a partial occluder.

Self-contained until sim_bridge's renderer exists (issue 3 says keep it small). Everything
comes from one seed, so a clip is reproducible anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class SyntheticClip:
    frames: list[np.ndarray]  # [H, W, 3] uint8 RGB
    boxes: np.ndarray  # [N, 4] x, y, w, h (0-based pixels), the target's visible extent
    seed: int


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


def make_clip(seed: int, frames: int = 60, width: int = 320, height: int = 240,
              distractor: bool = True, occluder: bool = True) -> SyntheticClip:
    rng = np.random.default_rng(seed)
    background = _texture(rng, height, width, 16)
    patch = _target_patch(rng)
    base_w, base_h = rng.uniform(24, 48), rng.uniform(24, 48)
    start = np.array([rng.uniform(0.25, 0.75) * width, rng.uniform(0.25, 0.75) * height])
    velocity = rng.uniform(-2.5, 2.5, size=2)
    turn = rng.uniform(-0.03, 0.03)
    scale_rate = rng.uniform(-0.004, 0.004)
    distractor_pos = np.array([rng.uniform(0, width), rng.uniform(0, height)])
    distractor_vel = rng.uniform(-1.5, 1.5, size=2)
    occluder_x = rng.uniform(0.2, 0.8) * width
    out_frames: list[np.ndarray] = []
    boxes = np.zeros((frames, 4))
    centre = start.copy()
    for i in range(frames):
        frame = background.copy()
        scale = float(np.clip(1.0 + scale_rate * i, 0.5, 1.8))
        w, h = base_w * scale, base_h * scale
        if distractor:
            d = np.mod(distractor_pos + distractor_vel * i, [width, height])
            _paste(frame, np.roll(patch, 1, axis=2), d[0] - w / 2, d[1] - h / 2, w, h)
        _paste(frame, patch, centre[0] - w / 2, centre[1] - h / 2, w, h)
        if occluder:
            cv2.rectangle(frame, (int(occluder_x), 0), (int(occluder_x) + 10, height), (30, 30, 30), -1)
        noise = rng.normal(0.0, 4.0, size=frame.shape)
        out_frames.append(np.clip(frame + noise, 0, 255).astype(np.uint8))
        x0, y0 = max(centre[0] - w / 2, 0.0), max(centre[1] - h / 2, 0.0)
        x1, y1 = min(centre[0] + w / 2, width), min(centre[1] + h / 2, height)
        boxes[i] = (x0, y0, max(x1 - x0, 1.0), max(y1 - y0, 1.0))
        # Smooth motion that turns and bounces off the frame edges.
        c, s = np.cos(turn), np.sin(turn)
        velocity = np.array([c * velocity[0] - s * velocity[1], s * velocity[0] + c * velocity[1]])
        centre = centre + velocity
        for axis, limit in ((0, width), (1, height)):
            if not (w / 2 <= centre[axis] <= limit - w / 2):
                velocity[axis] = -velocity[axis]
                centre[axis] = float(np.clip(centre[axis], w / 2, limit - w / 2))
    return SyntheticClip(out_frames, boxes, seed)


def _paste(frame: np.ndarray, patch: np.ndarray, x: float, y: float, w: float, h: float) -> None:
    """Alpha-free paste of `patch` resized to (w, h) at (x, y), cut at the frame border."""
    wi, hi = max(int(round(w)), 1), max(int(round(h)), 1)
    resized = cv2.resize(patch, (wi, hi), interpolation=cv2.INTER_LINEAR)
    xi, yi = int(round(x)), int(round(y))
    fx0, fy0 = max(xi, 0), max(yi, 0)
    fx1, fy1 = min(xi + wi, frame.shape[1]), min(yi + hi, frame.shape[0])
    if fx1 <= fx0 or fy1 <= fy0:
        return
    frame[fy0:fy1, fx0:fx1] = resized[fy0 - yi:fy1 - yi, fx0 - xi:fx1 - xi]
