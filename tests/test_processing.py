"""Processing: jitter, crops, targets and augmentation of one training sample."""

import dataclasses

import numpy as np
import pytest

from training.config import DataConfig
from training.processing import Processing, gaussian_heatmap, gaussian_radius, jitter_box

PLAIN = DataConfig(search_center_jitter=0.0, search_scale_jitter=0.0, grayscale_prob=0.0, joint_flip_prob=0.0,
                   image_flip_prob=0.0, brightness_jitter=0.0)


def _frame(rng):
    return rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)


def test_gaussian_radius_bug_version_hand_computed():
    # w = h = 4 cells: the third root is smallest: (-11.2 + sqrt(11.2^2 + 4 * 2.8 * 4.8)) / 2
    assert gaussian_radius(4, 4) == pytest.approx((-11.2 + np.sqrt(11.2 ** 2 + 4 * 2.8 * 4.8)) / 2)


def test_heatmap_peaks_at_the_rounded_centre():
    heat = gaussian_heatmap(np.array([0.375, 0.375, 0.25, 0.25]), 16)
    assert heat.shape == (16, 16) and heat[8, 8] == 1.0 and (heat == 1.0).sum() == 1
    assert 0 < heat[8, 9] < 1 and heat[0, 0] < 1e-3


def test_jitter_without_jitter_is_identity_and_with_jitter_moves():
    rng = np.random.default_rng(0)
    box = np.array([10.0, 20.0, 30.0, 40.0])
    assert np.allclose(jitter_box(box, rng, 0.0, 0.0), box)
    moved = np.array([jitter_box(box, rng, 3.0, 0.25) for _ in range(200)])
    centres = moved[:, :2] + moved[:, 2:] / 2
    assert np.abs(centres - (25, 40)).max() > 10 and np.abs(centres - (25, 40)).max() < 3 * np.sqrt(30 * 40 * 1.5 ** 2)


def test_unjittered_sample_centres_the_target_at_the_crop_middle():
    rng = np.random.default_rng(1)
    frame = _frame(rng)
    box = np.array([100.0, 80.0, 40.0, 40.0])
    out = Processing(PLAIN, 64, 128)([frame, frame], [box, box], frame, box, rng)
    assert out["template1"].shape == (3, 64, 64) and out["search"].shape == (3, 128, 128)
    assert np.allclose(out["search_box"].numpy(), (0.375, 0.375, 0.25, 0.25), atol=1e-6)
    assert out["heatmap"].shape == (8, 8) and float(out["heatmap"].max()) == 1.0
    assert abs(float(out["search"].mean())) < 2.5  # ImageNet-normalised


def test_flip_mirrors_the_search_box():
    rng = np.random.default_rng(2)
    frame = _frame(rng)
    box = np.array([100.0, 80.0, 20.0, 40.0])
    cfg = dataclasses.replace(PLAIN, search_center_jitter=1.0, image_flip_prob=1.0)
    plain = Processing(dataclasses.replace(cfg, image_flip_prob=0.0), 64, 128)(
        [frame, frame], [box, box], frame, box, np.random.default_rng(5))
    flipped = Processing(cfg, 64, 128)([frame, frame], [box, box], frame, box, np.random.default_rng(5))
    x, y, w, h = plain["search_box"].numpy()
    assert np.allclose(flipped["search_box"].numpy(), (1 - x - w, y, w, h), atol=1e-6)
    assert np.allclose(flipped["search"].numpy(), plain["search"].numpy()[:, :, ::-1], atol=1e-5)


def test_target_outside_the_search_crop_is_rejected():
    rng = np.random.default_rng(3)
    frame = _frame(rng)
    cfg = dataclasses.replace(PLAIN, search_center_jitter=50.0)  # centre thrown far away
    processing = Processing(cfg, 64, 128)
    box = np.array([100.0, 80.0, 20.0, 20.0])
    results = [processing([frame, frame], [box, box], frame, box, np.random.default_rng(s)) for s in range(20)]
    assert any(r is None for r in results)
