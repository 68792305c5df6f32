"""The one tracker contract used by evaluation, the companion and the simulator (after
pytracking's `BaseTracker`): `init(frame, box)`, `update(frame) -> TrackResult`.

Frames are [H, W, 3] uint8 RGB numpy arrays; boxes are (x, y, w, h) in 0-based pixel
coordinates of the frame, (x, y) the top-left corner.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .errors import StatrackError


class TrackerInputError(StatrackError, ValueError):
    """A frame or box the tracker cannot work with; the message says what is wrong."""


@dataclass(frozen=True)
class TrackResult:
    """One frame's answer.

    box: (x, y, w, h) pixels, always finite and inside the frame.
    score: confidence in [0, 1]; 0 when the network output was unusable.
    valid: False when the network produced NaN/inf and the previous box was kept.
    found: False when the tracker did not see the target in this frame (score below its lost
        threshold, or an unusable output) and `box` is only where it keeps looking. Such a box
        says nothing about where the target is: a consumer that turns boxes into positions
        must not take it as a sighting (a box held still in the image is a point moving with
        the camera).
    timing_ms: per-stage wall times ('preprocess', 'network', 'postprocess', 'total').
    """

    box: tuple[float, float, float, float]
    score: float
    valid: bool = True
    timing_ms: dict[str, float] = field(default_factory=dict)
    found: bool = True


@runtime_checkable
class Tracker(Protocol):
    name: str

    def init(self, frame: np.ndarray, box: tuple[float, float, float, float]) -> None: ...

    def update(self, frame: np.ndarray) -> TrackResult: ...


@runtime_checkable
class SearchGuidedTracker(Tracker, Protocol):
    """A tracker that can be told where to look in the next frame.

    A tracker alone searches around its own previous answer, so one bad frame (a box grown over
    two cars, a jump onto a look-alike, a guess while the target is occluded) becomes the next
    frame's search region. The companion's box filter knows where the target should be; with
    `update_near` it sets the search region, and the tracker still answers from the image."""

    def update_near(self, frame: np.ndarray, box: tuple[float, float, float, float]) -> TrackResult: ...


def validate_frame(frame: object) -> np.ndarray:
    """Return the frame as a contiguous [H, W, 3] uint8 array or raise TrackerInputError."""
    if not isinstance(frame, np.ndarray):
        raise TrackerInputError(f"frame must be a numpy array, got {type(frame).__name__}")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise TrackerInputError(f"frame must be [H, W, 3] RGB, got shape {frame.shape}")
    if frame.shape[0] < 2 or frame.shape[1] < 2:
        raise TrackerInputError(f"frame is too small: {frame.shape[1]}x{frame.shape[0]} pixels")
    if frame.dtype != np.uint8:
        if not np.issubdtype(frame.dtype, np.number) or not np.isfinite(frame).all():
            raise TrackerInputError(f"frame of dtype {frame.dtype} holds non-finite values")
        raise TrackerInputError(f"frame must be uint8, got {frame.dtype}")
    return np.ascontiguousarray(frame)


def validate_box(box: object, frame_shape: tuple[int, ...]) -> np.ndarray:
    """Return the box as float64 [4] or raise TrackerInputError; it must overlap the frame."""
    try:
        arr = np.asarray(box, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise TrackerInputError(f"box must be four numbers (x, y, w, h), got {box!r}") from None
    if arr.size != 4:
        raise TrackerInputError(f"box must be four numbers (x, y, w, h), got {arr.size}")
    if not np.isfinite(arr).all():
        raise TrackerInputError(f"box has non-finite values: {arr.tolist()}")
    x, y, w, h = arr
    if w <= 0 or h <= 0:
        raise TrackerInputError(f"box width and height must be positive, got w={w}, h={h}")
    height, width = frame_shape[:2]
    if x >= width or y >= height or x + w <= 0 or y + h <= 0:
        raise TrackerInputError(f"box {arr.tolist()} lies outside the {width}x{height} frame")
    return arr


def clip_box(box: np.ndarray, width: int, height: int, margin: float = 10.0) -> np.ndarray:
    """OSTrack `clip_box`: keep at least `margin` pixels of the box inside the frame.

    The margin shrinks on frames smaller than twice the margin so the result stays valid.
    """
    margin = min(margin, width / 2.0, height / 2.0)
    x1, y1, w, h = (float(v) for v in box)
    x2, y2 = x1 + w, y1 + h
    x1 = min(max(0.0, x1), width - margin)
    x2 = min(max(margin, x2), float(width))
    y1 = min(max(0.0, y1), height - margin)
    y2 = min(max(margin, y2), float(height))
    w = max(margin, x2 - x1)
    h = max(margin, y2 - y1)
    return np.array([x1, y1, w, h], dtype=np.float64)


def valid_boxes(boxes: np.ndarray) -> np.ndarray:
    """[N] bool: the rows of an [N, 4] x, y, w, h array that are finite and have an area. Datasets
    mark a missing target with NaN or zero rows; evaluation scores only the valid ones."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return np.isfinite(boxes).all(axis=1) & (boxes[:, 2] > 0) & (boxes[:, 3] > 0)


def iou_per_frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[N] intersection over union of two [N, 4] arrays of (x, y, w, h) boxes, row by row; 0 where
    either box is not finite or has no area, so a lost or unusable box scores as a miss."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    valid = valid_boxes(a) & valid_boxes(b)
    a, b = np.where(valid[:, None], a, 0.0), np.where(valid[:, None], b, 0.0)
    iw = np.clip(np.minimum(a[:, 0] + a[:, 2], b[:, 0] + b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0.0, None)
    ih = np.clip(np.minimum(a[:, 1] + a[:, 3], b[:, 1] + b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0.0, None)
    inter = iw * ih
    union = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter
    return np.where(valid, inter / np.where(valid, union, 1.0), 0.0)


def iou(a: np.ndarray | tuple, b: np.ndarray | tuple) -> float:
    """Intersection over union of two (x, y, w, h) boxes; 0 when either has no area or is not finite."""
    return float(iou_per_frame(a, b)[0])
