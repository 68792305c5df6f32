"""The simulator's true box as the tracker (`--tracker truth`), so control can be judged apart
from tracking.

It reads the truth that a simulated camera attaches to each frame; the mission only knows it as
a tracker that takes the whole frame (`update_frame`) instead of the image alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tracker.base import TrackResult

MIN_VISIBILITY = 0.3  # less of the target than this in view: the truth tracker "does not see" it


class TruthTracker:
    """Answers each frame with the simulator's true box; `found` is False when the target is out of
    view or mostly hidden (the box is then the true box if there is one, else the last one)."""

    name = "truth"

    def __init__(self) -> None:
        self._box: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def init(self, frame: np.ndarray, box) -> None:
        self._box = tuple(float(v) for v in box)

    def update_frame(self, frame: Any) -> TrackResult:
        """`frame`: anything with a `truth` attribute (a `companion.sources.Frame`)."""
        return self.from_truth(getattr(frame, "truth", None))

    def from_truth(self, truth: Any) -> TrackResult:
        box = getattr(truth, "box", None)
        seen = box is not None and float(getattr(truth, "visibility", 0.0)) >= MIN_VISIBILITY
        if box is not None:
            self._box = tuple(float(v) for v in box)
        return TrackResult(self._box, 1.0 if seen else 0.0, valid=seen, found=seen)
