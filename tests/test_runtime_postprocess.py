"""Post-processing beyond OSTrack's: size damping (SiamRPN's rule) and not-found holding
(pytracking's rule), pinned with a tiny STATrack whose head answers fixed maps."""

import numpy as np
import pytest
import torch

from tests.conftest import textured_frame
from tests.test_runtime import steered_model
from tracker.paths import POSTPROCESS
from tracker.runtime import RuntimeConfig, SpikingTracker


def test_without_post_processing_the_network_size_is_taken_as_is(rng):
    frame = textured_frame(rng, 480, 640)
    tracker = SpikingTracker(steered_model(size_norm=0.5), RuntimeConfig(**POSTPROCESS["ostrack"]))
    tracker.init(frame, (300, 200, 40, 40))
    # 0.5 of the 160-px search crop = 80 px, centred where the box was
    assert np.allclose(tracker.update(frame).box, (280, 180, 80, 80), atol=1e-4)


def test_size_moves_toward_the_network_by_size_lr_times_score(rng):
    frame = textured_frame(rng, 480, 640)
    tracker = SpikingTracker(steered_model(size_norm=0.5, score=0.9), RuntimeConfig(size_lr=0.5, lost_score=0.0))
    tracker.init(frame, (300, 200, 40, 40))
    first = tracker.update(frame).box
    lr = 0.5 * 0.9
    side = (1 - lr) * 40 + lr * 80
    assert np.allclose(first, (320 - side / 2, 220 - side / 2, side, side), atol=1e-3)
    # the next frame blends from the damped size, not from the network's last answer
    crop = 4 * side
    side2 = (1 - lr) * side + lr * 0.5 * crop
    assert np.allclose(tracker.update(frame).box[2:], (side2, side2), atol=1e-3)


def test_below_lost_score_the_box_and_template_stay(rng):
    frames = [textured_frame(rng, 480, 640) for _ in range(4)]
    held = SpikingTracker(steered_model(offset_cells=1.0, score=0.5),
                          RuntimeConfig(lost_score=0.6, update_interval=1, update_threshold=0.1))
    held.init(frames[0], (300, 200, 40, 40))
    template = held._template2.clone()
    for frame in frames[1:]:
        result = held.update(frame)
        assert np.allclose(result.box, (300, 200, 40, 40), atol=1e-4)
        assert result.valid and abs(result.score - 0.5) < 1e-5
        assert not result.found  # where it keeps looking, not a sighting
    assert torch.equal(held._template2, template)
    # just above the threshold the same network moves the box one cell (20 px) per frame
    moving = SpikingTracker(steered_model(offset_cells=1.0, score=0.5), RuntimeConfig(lost_score=0.4))
    assert RuntimeConfig().lost_score == POSTPROCESS["damped"]["lost_score"]
    moving.init(frames[0], (300, 200, 40, 40))
    found = moving.update(frames[1])
    assert np.allclose(found.box, (320, 200, 40, 40), atol=1e-4) and found.found


@pytest.mark.parametrize("fields", [{"size_lr": 0.0}, {"size_lr": 1.5}, {"lost_score": -0.1}, {"lost_score": 1.0}])
def test_out_of_range_settings_are_refused(fields):
    with pytest.raises(ValueError):
        RuntimeConfig(**fields)
