"""OpenCV baselines behind the Tracker protocol."""

import numpy as np
import pytest

from tracker.base import Tracker, TrackerInputError, iou
from tracker.baselines import OpenCVTracker, available_opencv_trackers
from training.datasets.synthetic import make_clip


def test_mil_is_available_and_follows_a_synthetic_target():
    assert "mil" in available_opencv_trackers()
    tracker = OpenCVTracker("opencv-mil")
    assert isinstance(tracker, Tracker) and tracker.name == "opencv-mil"
    # MIL's samples come from a generator inside OpenCV that carries over from one tracker to
    # the next in a process (cv2.setRNGSeed does not reach it), so a clip's result depends on
    # the MIL runs before it: on clip 0 it ranged over 0.23-0.87 mean IoU. Clip 9 stayed in
    # 0.63-0.80 over ten successive runs; the median of three is what is pinned.
    clip = make_clip(9, frames=25, distractor=False, occluder=False)
    means = []
    for _ in range(3):
        tracker.init(clip.frames[0], tuple(clip.boxes[0]))
        means.append(np.mean([iou(tracker.update(f).box, b) for f, b in zip(clip.frames[1:], clip.boxes[1:])]))
    assert np.median(means) > 0.5


def test_unknown_or_missing_tracker_kinds_explain_themselves():
    with pytest.raises(ValueError, match="unknown OpenCV tracker"):
        OpenCVTracker("opencv-magic")
    missing = [k for k in ("kcf", "csrt") if k not in available_opencv_trackers()]
    for kind in missing:
        with pytest.raises(ValueError, match="opencv-contrib"):
            OpenCVTracker(kind)


def test_update_before_init_is_an_error():
    with pytest.raises(TrackerInputError, match="before init"):
        OpenCVTracker("mil").update(np.zeros((20, 20, 3), np.uint8))
