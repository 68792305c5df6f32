"""SpikingTracker: crops, map-back, template update, odd inputs, and NaN from the network."""

import math

import numpy as np
import pytest
import torch

from tests.conftest import textured_frame
from tracker.base import TrackerInputError, clip_box
from tracker.crops import crop, crop_window
from tracker.model import build_model
from tracker.runtime import RuntimeConfig, SpikingTracker


def steered_model(offset_cells: float = 0.0, size_norm: float = 0.25, score: float = 0.9):
    """A real tiny STATrack whose head's final 1x1 convs are set to constants: a uniform score
    (the Hanning window then picks cell (3, 3) of the 8x8 map), a fixed offset and size."""
    torch.manual_seed(0)
    model = build_model("statrack_tiny").eval()
    head = model.head
    with torch.no_grad():
        for branch, bias in ((head.score_branch, [math.log(score / (1 - score))]),
                             (head.offset_branch, [1.0 + offset_cells, 1.0]),
                             (head.size_branch, [math.log(size_norm / (1 - size_norm))] * 2)):
            branch[-1].weight.zero_()
            branch[-1].bias.copy_(torch.tensor(bias))
    return model


def test_box_mapped_back_to_the_frame_exactly(rng):
    frame = textured_frame(rng, 240, 320)
    tracker = SpikingTracker(steered_model())
    tracker.init(frame, (100, 80, 40, 40))
    result = tracker.update(frame)
    # Cell 3 + offset 1 = 4 = the centre of 8 cells; size 0.25 of the 160-px crop = 40 px.
    assert np.allclose(result.box, (100, 80, 40, 40), atol=1e-4)
    assert result.valid and abs(result.score - 0.9) < 1e-5
    assert set(result.timing_ms) == {"preprocess", "network", "postprocess", "total"}


def test_offset_moves_the_box_by_crop_cells(rng):
    frame = textured_frame(rng, 480, 640)
    tracker = SpikingTracker(steered_model(offset_cells=1.0))
    tracker.init(frame, (200, 200, 40, 40))
    first = tracker.update(frame)
    second = tracker.update(frame)
    # One cell of an 8-cell, 160-px crop is 20 px; the search follows the previous box.
    assert np.allclose(first.box, (220, 200, 40, 40), atol=1e-4)
    assert np.allclose(second.box, (240, 200, 40, 40), atol=1e-4)


def test_template_slot_two_replaced_every_interval_only_when_confident(rng):
    frames = [textured_frame(rng, 120, 160) for _ in range(7)]
    tracker = SpikingTracker(steered_model(score=0.9), RuntimeConfig(update_interval=3, update_threshold=0.7))
    tracker.init(frames[0], (60, 40, 30, 30))
    first_slot = tracker._template1.clone()
    snapshots = []
    for frame in frames[1:]:
        tracker.update(frame)
        snapshots.append(tracker._template2.clone())
    changed = [not torch.equal(a, b) for a, b in zip([first_slot] + snapshots[:-1], snapshots)]
    assert changed == [False, False, True, False, False, True]
    assert torch.equal(tracker._template1, first_slot)

    shy = SpikingTracker(steered_model(score=0.5), RuntimeConfig(update_interval=1, update_threshold=0.7))
    shy.init(frames[0], (60, 40, 30, 30))
    before = shy._template2.clone()
    for frame in frames[1:4]:
        shy.update(frame)
    assert torch.equal(shy._template2, before)


@pytest.mark.parametrize("shape,box", [
    ((17, 23), (2, 3, 5, 5)),            # frame smaller than a crop
    ((720, 1280), (1270, 700, 30, 40)),  # box hanging over the bottom-right border
    ((240, 320), (0, 0, 1, 1)),          # tiny box in a corner
    ((240, 320), (-500, -400, 2000, 1500)),  # box much larger than the frame
])
def test_odd_frames_and_boxes_give_finite_boxes_inside_the_frame(rng, shape, box):
    frame = textured_frame(rng, *shape)
    tracker = SpikingTracker(build_model("statrack_tiny"))
    tracker.init(frame, box)
    for _ in range(3):
        r = tracker.update(frame)
        x, y, w, h = r.box
        assert all(math.isfinite(v) for v in r.box) and w > 0 and h > 0
        assert x >= 0 and y >= 0 and x + w <= shape[1] + 1e-6 and y + h <= shape[0] + 1e-6


def test_nan_from_the_network_keeps_the_previous_box(rng, caplog):
    frame = textured_frame(rng, 120, 160)
    model = build_model("statrack_tiny")
    with torch.no_grad():
        model.head.size_branch[-1].bias.fill_(float("nan"))
    tracker = SpikingTracker(model)
    tracker.init(frame, (50, 40, 30, 20))
    r = tracker.update(frame)
    assert not r.valid and r.score == 0.0
    assert np.allclose(r.box, (50, 40, 30, 20))
    assert "not finite" in caplog.text


def test_invalid_inputs_raise_clear_errors(rng):
    frame = textured_frame(rng, 60, 80)
    tracker = SpikingTracker(build_model("statrack_tiny"))
    with pytest.raises(TrackerInputError, match="before init"):
        tracker.update(frame)
    bad_inputs = [
        (frame.astype(np.float32), (1, 1, 5, 5), "uint8"),
        (frame[:, :, :2], (1, 1, 5, 5), r"\[H, W, 3\]"),
        (np.full((60, 80, 3), np.nan), (1, 1, 5, 5), "non-finite"),
        ("not a frame", (1, 1, 5, 5), "numpy array"),
        (frame, (1, 1, float("nan"), 5), "non-finite"),
        (frame, (1, 1, 0, 5), "positive"),
        (frame, (500, 500, 5, 5), "outside"),
        (frame, (1, 2, 3), "four numbers"),
    ]
    for img, box, message in bad_inputs:
        with pytest.raises(TrackerInputError, match=message):
            tracker.init(img, box)
    tracker.init(frame, (10, 10, 20, 20))
    with pytest.raises(TrackerInputError, match="RGB"):
        tracker.update(frame[:, :, 0])


def test_crop_takes_the_right_pixels_and_pads_with_zeros():
    frame = np.zeros((100, 100, 3), dtype=np.uint8)
    frame[40:60, 40:60] = 200  # a 20x20 square at (40, 40)
    window = crop_window(np.array([40.0, 40.0, 20.0, 20.0]), factor=2.0, out_size=40)
    patch = crop(frame, window)
    # Crop side 40 px centred on (50, 50) at scale 1: the square fills the middle half.
    assert patch.shape == (40, 40, 3)
    assert (patch[12:28, 12:28] == 200).all() and (patch[:8] == 0).all()
    edge = crop(frame, crop_window(np.array([0.0, 0.0, 10.0, 10.0]), factor=4.0, out_size=40))
    assert (edge[:12, :12] == 0).all()  # outside the frame: zero padding
    back = window.to_frame(np.array([0.5, 0.5, 0.5, 0.5]))
    assert np.allclose(back, (40, 40, 20, 20))
    assert np.allclose(window.box_to_crop_norm(np.array([40, 40, 20, 20])), (0.25, 0.25, 0.5, 0.5))


def test_clip_box_keeps_a_margin_inside_the_frame():
    assert np.allclose(clip_box(np.array([-50, -50, 30, 30]), 100, 80), (0, 0, 10, 10))
    assert np.allclose(clip_box(np.array([95, 75, 30, 30]), 100, 80), (90, 70, 10, 10))
    assert np.allclose(clip_box(np.array([4, 4, 5, 5]), 6, 6), (3, 3, 3, 3))  # margin shrinks to half the frame


def test_spike_mode_tracker_matches_integer_mode(rng):
    frames = [textured_frame(rng, 120, 160) for _ in range(4)]
    torch.manual_seed(0)
    model = build_model("statrack_tiny")
    boxes = {}
    for mode in ("integer", "spikes"):
        tracker = SpikingTracker(model, RuntimeConfig(mode=mode))
        tracker.init(frames[0], (60, 40, 30, 30))
        boxes[mode] = [tracker.update(f).box for f in frames[1:]]
    assert np.allclose(boxes["integer"], boxes["spikes"], atol=1e-3)
