"""Synthetic clips are deterministic from their seed and their boxes describe the target."""

import numpy as np

from training.datasets.synthetic import make_clip


def test_same_seed_same_clip_other_seed_other_clip():
    a, b, c = make_clip(5, frames=6), make_clip(5, frames=6), make_clip(6, frames=6)
    assert all(np.array_equal(x, y) for x, y in zip(a.frames, b.frames))
    assert np.array_equal(a.boxes, b.boxes)
    assert not np.array_equal(a.frames[0], c.frames[0])


def test_boxes_stay_inside_the_frame_and_the_target_moves():
    clip = make_clip(2, frames=40, width=200, height=150)
    x, y, w, h = clip.boxes.T
    assert (x >= 0).all() and (y >= 0).all() and (x + w <= 200).all() and (y + h <= 150).all()
    centres = clip.boxes[:, :2] + clip.boxes[:, 2:] / 2
    assert np.linalg.norm(centres[-1] - centres[0]) > 5 or np.abs(np.diff(centres, axis=0)).sum() > 20
