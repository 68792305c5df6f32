"""Processing: jitter, crops, targets and augmentation of one training sample."""

import dataclasses

import numpy as np
import pytest
import torch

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


def _sharpness(image: np.ndarray) -> float:
    import cv2

    return float(cv2.Laplacian(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var())


def test_motion_blur_softens_and_jpeg_compresses_without_moving_the_box():
    from training.degrade import jpeg, motion_blur

    rng = np.random.default_rng(11)
    crop = rng.integers(0, 256, size=(128, 128, 3), dtype=np.uint8)
    blurred = motion_blur(crop, rng, 9)
    assert blurred.shape == crop.shape and blurred.dtype == np.uint8
    assert _sharpness(blurred) < 0.5 * _sharpness(crop)
    assert abs(float(blurred.mean()) - float(crop.mean())) < 2.0  # a normalised kernel keeps brightness
    squeezed = jpeg(crop, rng, (30, 30))
    assert squeezed.shape == crop.shape and np.abs(squeezed.astype(int) - crop).mean() > 5
    assert abs(float(squeezed.mean()) - float(crop.mean())) < 3.0
    # through Processing: both on, the box is the plain sample's and the pixels are not
    rng_frame = np.random.default_rng(12)
    frame = _frame(rng_frame)
    box = np.array([100.0, 80.0, 40.0, 40.0])
    plain = Processing(PLAIN, 64, 128)([frame, frame], [box, box], frame, box, np.random.default_rng(3))
    cfg = dataclasses.replace(PLAIN, motion_blur_prob=1.0, jpeg_prob=1.0)
    degraded = Processing(cfg, 64, 128)([frame, frame], [box, box], frame, box, np.random.default_rng(3))
    assert np.allclose(degraded["search_box"].numpy(), plain["search_box"].numpy())
    assert not np.allclose(degraded["search"].numpy(), plain["search"].numpy())


def test_rotation_turns_the_crop_and_grows_the_box_around_the_turned_target():
    from training.degrade import rotate

    crop = np.zeros((128, 128, 3), dtype=np.uint8)
    crop[48:80, 32:96] = 255  # a 64 x 32 bright bar at the centre
    box = np.array([0.25, 0.375, 0.5, 0.25])
    turned, moved = rotate(crop, box, np.random.default_rng(4), 20.0)
    x, y, w, h = moved
    assert w * h > box[2] * box[3] * 1.05  # the box of a turned bar is larger than the bar's
    assert abs(x + w / 2 - 0.5) < 0.01 and abs(y + h / 2 - 0.5) < 0.01  # turned about the centre
    lit = np.argwhere(turned[..., 0] > 128)
    (r0, c0), (r1, c1) = lit.min(axis=0), lit.max(axis=0)
    assert abs(c0 / 128 - x) < 0.03 and abs((c1 + 1) / 128 - (x + w)) < 0.03  # the box holds the turned bar
    assert abs(r0 / 128 - y) < 0.03 and abs((r1 + 1) / 128 - (y + h)) < 0.03
    unturned, same = rotate(crop, box, np.random.default_rng(4), 0.0)
    assert np.array_equal(unturned, crop) and np.allclose(same, box)


class _ProcessingBeforeDegradations(Processing):
    """The processing as it was before training/degrade.py: no degradation step at all."""

    def _degrade(self, crops, rng):
        return crops


def test_degradations_that_are_off_draw_nothing():
    """A recipe without the degradations samples exactly what it did before they existed: the same
    crops as the processing without a degradation step, and the same random draws (the generator's
    state after five samples is the one recorded before training/degrade.py). Compared sample to
    sample rather than against stored pixel sums, which move with OpenCV's resampling version."""
    frame = _frame(np.random.default_rng(13))
    box = np.array([100.0, 80.0, 40.0, 40.0])
    cfg = dataclasses.replace(PLAIN, search_center_jitter=1.0, search_scale_jitter=0.3, brightness_jitter=0.3,
                              grayscale_prob=0.3, image_flip_prob=0.5)

    def five(processing, rng):
        return [processing([frame, frame], [box, box], frame, box, rng) for _ in range(5)]

    rng, rng_before = np.random.default_rng(9), np.random.default_rng(9)
    samples = five(Processing(cfg, 64, 128), rng)
    before = five(_ProcessingBeforeDegradations(cfg, 64, 128), rng_before)
    for sample, old in zip(samples, before):
        for key in ("template1", "template2", "search", "search_box", "heatmap"):
            assert torch.equal(sample[key], old[key]), key
    assert len({round(float(s["search"].double().sum()), 3) for s in samples}) == 5  # the jitter did draw
    assert rng.uniform() == rng_before.uniform() == 0.21957669144976344
    rng = np.random.default_rng(9)
    five(Processing(dataclasses.replace(cfg, jpeg_prob=0.5), 64, 128), rng)
    assert rng.uniform() != 0.21957669144976344  # turned on, it draws


def test_bad_degradation_settings_are_refused():
    with pytest.raises(ValueError, match="jpeg_quality"):
        DataConfig(jpeg_quality=(0, 90))
    with pytest.raises(ValueError, match="motion_blur_prob"):
        DataConfig(motion_blur_prob=1.5)
