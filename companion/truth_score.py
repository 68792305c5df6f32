"""Scoring a flight against the simulator's truth: the share of frames with the target in view,
the tracker's IoU, and the distance and height errors of the vehicle at every setpoint tick.

The mission that flies knows nothing of truth; it hands each processed frame and each tick to
an observer. The same observer scores a flight's report, the mission scorecard (which reads
those reports) and a replay (which feeds it the recorded frames and ticks in their recorded
order), so the three agree by construction. Truth is duck-typed (`box`, `visibility`,
`in_view`, `target_ned`): the simulator's `Truth` in a flight, a recorded dict in a replay.
"""

from __future__ import annotations

import math
import threading
from array import array
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from tracker.base import iou


def truth_from_record(record: dict | None) -> Any:
    """A recorded truth (the recording's `truth` topic) as the attributes the observer reads."""
    if record is None:
        return None
    box = record.get("box")
    return SimpleNamespace(box=tuple(float(v) for v in box) if box is not None else None,
                           visibility=float(record.get("visibility", 0.0)), in_view=bool(record.get("in_view")),
                           target_ned=record.get("target_ned"))


def _stats(values: "Sequence[float] | array") -> dict:
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return {"mean": None, "rms": None, "n": 0}
    return {"mean": float(arr.mean()), "rms": float(math.sqrt((arr ** 2).mean())), "n": int(arr.size)}


class TruthScore:
    """Collects the truth-based measurements of one flight (thread-safe: frames arrive from the
    vision loop, ticks from the setpoint loop).

    `standoff_m` and `height_m` are the follow distance and height the errors are taken from.
    Distance errors use the truth of the newest frame handed in before the tick, as the flight
    itself saw it.
    """

    def __init__(self, standoff_m: float, height_m: float) -> None:
        self.standoff_m, self.height_m = float(standoff_m), float(height_m)
        self._lock = threading.Lock()
        self._truth: Any = None
        # typed arrays, not lists: a tick adds 3 and a frame 2 values, for the whole flight; as
        # Python floats in lists an hour's follow kept ~11 MB, as machine values ~3 MB
        self.in_view = array("b")  # 1 in view, 0 not
        self.ious = array("d")
        self.tick_times = array("d")
        self.distance_errors = array("d")
        self.height_errors = array("d")

    def frame(self, truth: Any, box: Sequence[float] | None, initial: bool = False) -> None:
        """One processed frame: its truth and the tracker's box. The frame a tracker was
        initialised on counts only as the truth that later ticks are measured against."""
        with self._lock:
            self._truth = truth
            if truth is None or initial:
                return
            self.in_view.append(bool(truth.in_view))
            if truth.box is not None and box is not None:
                self.ious.append(iou(tuple(box), tuple(truth.box)))

    def tick(self, t: float, position_ned: Sequence[float]) -> None:
        """One setpoint tick with the vehicle at `position_ned`."""
        with self._lock:
            truth = self._truth
            target = getattr(truth, "target_ned", None)
            if target is None:
                return
            n, e, d = (float(v) for v in position_ned[:3])
            self.tick_times.append(float(t))
            self.distance_errors.append(math.hypot(n - float(target[0]), e - float(target[1])) - self.standoff_m)
            self.height_errors.append(-d - self.height_m)

    def report(self) -> dict:
        with self._lock:
            return {
                "in_view_fraction": float(np.mean(self.in_view)) if self.in_view else None,
                "distance_error_m": _stats(self.distance_errors),
                "height_error_m": _stats(self.height_errors),
                "tracker_iou_mean": float(np.mean(self.ious)) if self.ious else None,
            }

    @staticmethod
    def empty_report() -> dict:
        """The same keys with nothing measured (a flight without truth: a real camera)."""
        return TruthScore(0.0, 0.0).report()
