"""Slot 2 of the template list is refreshed only from a box that still overlaps the box it was
searched around: a confident one-frame jump (to a look-alike) must not become a template.

Pinned with the tiny STATrack whose head answers fixed maps: an offset of one cell moves a
40-px box 20 px per frame (IoU 0.33 with the searched box), a quarter cell 5 px (IoU 0.78)."""

import pytest
import torch

from tests.conftest import textured_frame
from tests.test_runtime import steered_model
from tracker.runtime import RuntimeConfig, SpikingTracker

EVERY_FRAME = dict(update_interval=1, update_threshold=0.7)


def _slot_two_changes(tracker: SpikingTracker, frames, hints=None) -> list[bool]:
    changes = []
    for k, frame in enumerate(frames):
        before = tracker._template2.clone()
        if hints is None:
            tracker.update(frame)
        else:
            tracker.update_near(frame, hints[k])
        changes.append(not torch.equal(before, tracker._template2))
    return changes


def test_a_confident_box_that_jumped_off_the_searched_box_is_not_taken_as_template(rng):
    frames = [textured_frame(rng, 480, 640) for _ in range(4)]
    guarded = SpikingTracker(steered_model(offset_cells=1.0, score=0.9), RuntimeConfig(**EVERY_FRAME))
    guarded.init(frames[0], (300, 200, 40, 40))
    first_slot = guarded._template1.clone()
    assert _slot_two_changes(guarded, frames[1:]) == [False, False, False]
    assert guarded.box[0] == pytest.approx(360, abs=1e-3)  # the box itself still moved, 20 px a frame
    assert torch.equal(guarded._template1, first_slot)

    paper_rule = SpikingTracker(steered_model(offset_cells=1.0, score=0.9),
                                RuntimeConfig(update_min_iou=0.0, **EVERY_FRAME))
    paper_rule.init(frames[0], (300, 200, 40, 40))
    assert _slot_two_changes(paper_rule, frames[1:]) == [True, True, True]


def test_a_box_that_moved_a_few_pixels_still_refreshes_the_template(rng):
    frames = [textured_frame(rng, 480, 640) for _ in range(4)]
    tracker = SpikingTracker(steered_model(offset_cells=0.25, score=0.9), RuntimeConfig(**EVERY_FRAME))
    tracker.init(frames[0], (300, 200, 40, 40))
    assert _slot_two_changes(tracker, frames[1:]) == [True, True, True]


def test_with_a_caller_prediction_the_box_is_compared_with_the_prediction(rng):
    """update_near searches around the caller's box: an answer there is no jump, even far from
    the previous answer; an answer a cell away from it is."""
    frames = [textured_frame(rng, 480, 640) for _ in range(3)]
    hints = [(400, 300, 40, 40), (100, 80, 40, 40)]
    at_hint = SpikingTracker(steered_model(offset_cells=0.0, score=0.9), RuntimeConfig(**EVERY_FRAME))
    at_hint.init(frames[0], (200, 150, 40, 40))
    assert _slot_two_changes(at_hint, frames[1:], hints) == [True, True]

    off_hint = SpikingTracker(steered_model(offset_cells=1.0, score=0.9), RuntimeConfig(**EVERY_FRAME))
    off_hint.init(frames[0], (200, 150, 40, 40))
    assert _slot_two_changes(off_hint, frames[1:], hints) == [False, False]


@pytest.mark.parametrize("value", [-0.1, 1.0])
def test_out_of_range_overlap_is_refused(value):
    with pytest.raises(ValueError, match="update_min_iou"):
        RuntimeConfig(update_min_iou=value)
