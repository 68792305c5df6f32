"""The box filter guides the tracker's search: `update_near` looks where it is told, and the
pipeline offers its prediction only while it is fresh and inside the image."""

import numpy as np
import pytest

from companion.control import FollowConfig
from companion.filter import FilterConfig
from companion.geometry import CameraModel
from companion.pipeline import FollowPipeline, Pose
from companion.safety import SafetyConfig
from tests.conftest import textured_frame
from tests.test_runtime import steered_model
from tracker.base import SearchGuidedTracker, TrackerInputError
from tracker.baselines import OpenCVTracker
from tracker.runtime import SpikingTracker

CAMERA = CameraModel()
POSE = Pose((0.0, 0.0, -15.0), 0.0, 0.0, 0.0)


def test_update_near_searches_around_the_given_box(rng):
    frame = textured_frame(rng, 480, 640)
    tracker = SpikingTracker(steered_model())
    tracker.init(frame, (100, 80, 40, 40))
    # The steered head answers the search crop's centre at 1/4 of its size: the given box.
    result = tracker.update_near(frame, (400, 300, 60, 60))
    assert np.allclose(result.box, (400, 300, 60, 60), atol=1e-4)
    # and the next plain update continues from there, not from the init box
    assert np.allclose(tracker.update(frame).box, (400, 300, 60, 60), atol=1e-4)


def test_update_near_refuses_bad_boxes_and_an_uninitialised_tracker(rng):
    frame = textured_frame(rng, 240, 320)
    tracker = SpikingTracker(steered_model())
    with pytest.raises(TrackerInputError, match="before init"):
        tracker.update_near(frame, (10, 10, 20, 20))
    tracker.init(frame, (100, 80, 40, 40))
    with pytest.raises(TrackerInputError, match="outside"):
        tracker.update_near(frame, (500, 400, 20, 20))
    with pytest.raises(TrackerInputError, match="non-finite"):
        tracker.update_near(frame, (float("nan"), 10, 20, 20))


def test_only_trackers_that_can_be_guided_claim_to_be():
    assert isinstance(SpikingTracker(steered_model()), SearchGuidedTracker)
    assert not isinstance(OpenCVTracker("mil"), SearchGuidedTracker)


def _pipeline(**filter_fields) -> FollowPipeline:
    return FollowPipeline(CAMERA, FollowConfig(), SafetyConfig(), FilterConfig(**filter_fields))


def test_search_box_is_the_filter_prediction_while_fresh():
    p = _pipeline(max_coast_s=2.0)
    assert p.search_box(0.0) is None  # nothing measured yet
    for i in range(10):  # a box moving right at 100 px/s
        p.measure(0.05 * i, (200.0 + 5.0 * i, 150.0, 40.0, 30.0), 0.9, POSE)
    guided = p.search_box(0.5)
    assert guided == pytest.approx(p.box_filter.box_at(0.5))
    assert guided[0] > 245.0  # predicted ahead of the last measurement, not stuck at it
    # rejected boxes (low score) do not move it: the filter coasts
    p.measure(0.5, (10.0, 10.0, 300.0, 300.0), 0.1, POSE)
    assert p.search_box(0.55) == pytest.approx(p.box_filter.box_at(0.55))
    assert p.search_box(0.55)[2] < 60.0
    assert p.search_box(0.45 + 2.01) is None  # older than max_coast_s: the tracker's own box


def test_search_box_is_none_when_off_or_predicted_outside_the_image():
    off = _pipeline(guide_tracker=False)
    off.measure(0.0, (200.0, 150.0, 40.0, 30.0), 0.9, POSE)
    assert off.search_box(0.05) is None
    edge = _pipeline()
    for i in range(10):  # leaving the image to the right at 400 px/s
        edge.measure(0.05 * i, (500.0 + 20.0 * i, 150.0, 40.0, 30.0), 0.9, POSE)
        if i == 4:  # box centre near x = 600: still inside the 640-px image
            assert edge.search_box(0.25) is not None
    assert edge.search_box(0.5) is None
