"""OpenCV trackers behind the `Tracker` protocol, for comparisons.

Only trackers that need no downloaded model are offered: MIL is in every OpenCV build; KCF,
CSRT, MOSSE, MedianFlow, Boosting and TLD exist only in opencv-contrib builds and are listed
when the installed build has them. (DaSiamRPN, Nano and Vit need ONNX/Caffe weights.)
"""

from __future__ import annotations

import logging
import time
from typing import Callable

import cv2
import numpy as np

from .base import TrackerInputError, TrackResult, clip_box, validate_box, validate_frame

log = logging.getLogger(__name__)


def _factory(*paths: str) -> Callable[[], object] | None:
    """The first constructor that exists among dotted names such as 'legacy.TrackerKCF_create'."""
    for path in paths:
        obj: object = cv2
        for part in path.split("."):
            obj = getattr(obj, part, None)
            if obj is None:
                break
        if obj is not None and callable(obj):
            return obj  # type: ignore[return-value]
    return None


_CANDIDATES: dict[str, tuple[str, ...]] = {
    "mil": ("TrackerMIL_create", "TrackerMIL.create"),
    "kcf": ("TrackerKCF_create", "TrackerKCF.create", "legacy.TrackerKCF_create"),
    "csrt": ("TrackerCSRT_create", "TrackerCSRT.create", "legacy.TrackerCSRT_create"),
    "mosse": ("legacy.TrackerMOSSE_create",),
    "medianflow": ("legacy.TrackerMedianFlow_create",),
    "boosting": ("legacy.TrackerBoosting_create",),
    "tld": ("legacy.TrackerTLD_create",),
}


def available_opencv_trackers() -> list[str]:
    """Names usable as `opencv-<name>` with the installed OpenCV build."""
    return [name for name, paths in _CANDIDATES.items() if _factory(*paths) is not None]


class OpenCVTracker:
    """An OpenCV tracker on RGB frames. Score is 1.0 when OpenCV reports success, else 0.0.

    MIL is not repeatable within a process: its samples come from a generator inside OpenCV
    that carries over from one tracker to the next and that cv2.setRNGSeed does not reset, so
    a video's boxes depend on the MIL runs before it (a fresh process in the same order gives
    the same figures). Compare MIL over several videos, not one.
    """

    def __init__(self, kind: str = "mil") -> None:
        kind = kind.lower().removeprefix("opencv-")
        if kind not in _CANDIDATES:
            raise ValueError(f"unknown OpenCV tracker {kind!r}; known: {', '.join(_CANDIDATES)}")
        factory = _factory(*_CANDIDATES[kind])
        if factory is None:
            raise ValueError(f"OpenCV {cv2.__version__} in this environment has no {kind.upper()} tracker "
                             f"(available: {', '.join(available_opencv_trackers())}); "
                             "KCF and CSRT need opencv-contrib-python-headless")
        self.kind = kind
        self.name = f"opencv-{kind}"
        self._factory = factory
        self._impl: object | None = None
        self._box: np.ndarray | None = None

    def init(self, frame: np.ndarray, box: tuple[float, float, float, float]) -> None:
        frame = validate_frame(frame)
        arr = validate_box(box, frame.shape)
        height, width = frame.shape[:2]
        arr = clip_box(arr, width, height, margin=min(2.0, arr[2], arr[3]))
        self._impl = self._factory()
        rect = tuple(int(round(v)) for v in (arr[0], arr[1], max(arr[2], 1), max(arr[3], 1)))
        self._impl.init(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), rect)  # type: ignore[attr-defined]
        self._box = arr

    def update(self, frame: np.ndarray) -> TrackResult:
        if self._impl is None or self._box is None:
            raise TrackerInputError("update() called before init()")
        start = time.perf_counter()
        frame = validate_frame(frame)
        height, width = frame.shape[:2]
        ok, rect = self._impl.update(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))  # type: ignore[attr-defined]
        box = np.asarray(rect, dtype=np.float64)
        valid = bool(ok) and box.size == 4 and np.isfinite(box).all() and box[2] > 0 and box[3] > 0
        if valid:
            self._box = clip_box(box, width, height, margin=2.0)
        total = (time.perf_counter() - start) * 1e3
        return TrackResult(tuple(float(v) for v in self._box), 1.0 if valid else 0.0, valid=valid,
                           timing_ms={"total": total, "network": total}, found=valid)
