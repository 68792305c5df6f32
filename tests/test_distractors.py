"""Hard negatives: another sequence's target pasted beside the sample's target in the search crop."""

import dataclasses

import cv2
import numpy as np
import pytest

from training.config import DataConfig
from training.datasets.otb import OTBFolders
from training.distractors import donor_patch, paste_distractor
from training.processing import Processing
from training.sampler import PairDataset, PairSampler

# the colour of each sequence's target in the little OTB folder below (RGB)
COLOURS = {"seq_a": (250, 20, 20), "seq_b": (20, 250, 20), "seq_c": (20, 20, 250)}
BOX = (60, 40, 24, 32)


def _otb_root(tmp_path, names=tuple(COLOURS)):
    """An OTB-layout folder: per sequence 24 grey 160x120 frames with one solid target of the
    sequence's own colour drifting right, and its ground truth."""
    for name in names:
        (tmp_path / name / "img").mkdir(parents=True)
        rows = []
        for i in range(24):
            frame = np.full((120, 160, 3), 110, dtype=np.uint8)
            x, y, w, h = BOX[0] + i, BOX[1], BOX[2], BOX[3]
            frame[y:y + h, x:x + w] = COLOURS[name]
            cv2.imwrite(str(tmp_path / name / "img" / f"{i + 1:08d}.png"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            rows.append(f"{x},{y},{w},{h}")
        (tmp_path / name / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    return tmp_path


def test_the_patch_lands_beside_the_target_and_leaves_the_target_alone():
    crop = np.zeros((128, 128, 3), dtype=np.uint8)
    target = np.array([0.375, 0.375, 0.25, 0.25])  # pixels 48..80 on both axes
    patch = np.full((30, 20, 3), 200, dtype=np.uint8)
    areas = []
    for seed in range(30):
        out = paste_distractor(crop, target, patch, np.random.default_rng(seed), (0.6, 1.6))
        assert not np.shares_memory(out, crop) and crop.max() == 0  # the input is left as it was
        assert out[48:80, 48:80].max() == 0  # the target's pixels are untouched
        painted = np.argwhere(out[..., 0] > 100)
        assert painted.size, seed
        (r0, c0), (r1, c1) = painted.min(axis=0), painted.max(axis=0) + 1
        assert c0 >= 80 or c1 <= 48 or r0 >= 80 or r1 <= 48  # beside the target, not over it
        areas.append((r1 - r0) * (c1 - c0) / (32 * 32))
    # the painted core is the patch less its feathered rim: within the scale range, and spread
    assert 0.3 < min(areas) and max(areas) < 1.7 and max(areas) / min(areas) > 1.5


def test_a_crop_without_room_beside_the_target_is_returned_unchanged():
    crop = np.zeros((128, 128, 3), dtype=np.uint8)
    whole = np.array([0.02, 0.02, 0.96, 0.96])
    out = paste_distractor(crop, whole, np.full((30, 20, 3), 200, np.uint8), np.random.default_rng(0), (0.6, 1.6))
    assert out is crop


def test_the_donor_is_another_sequences_target(tmp_path):
    dataset = OTBFolders(_otb_root(tmp_path))
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(40):
        patch = donor_patch(dataset, 0, rng)  # seq_a's sample: the donor is seq_b's or seq_c's target
        assert patch.shape[:2] == (BOX[3], BOX[2])
        colour = tuple(int(v) for v in patch[BOX[3] // 2, BOX[2] // 2])
        assert colour != COLOURS["seq_a"]
        seen.add(colour)
    assert seen == {COLOURS["seq_b"], COLOURS["seq_c"]}
    assert donor_patch(OTBFolders(_otb_root(tmp_path / "one", ("seq_a",))), 0, rng) is None


def test_pasting_off_samples_exactly_what_the_sampler_did_without_it(tmp_path):
    """Off (the default), the sampler draws nothing for distractors: each sample is the one the
    sampler and processing give without the distractor step."""
    dataset = OTBFolders(_otb_root(tmp_path))
    cfg = DataConfig(max_gap=10)
    pairs = PairDataset(PairSampler([dataset], [1.0], cfg), Processing(cfg, 64, 128), 3, 20)
    for index in range(4):
        rng = np.random.default_rng([3, index])
        ds, seq, template_ids, search_id = pairs.sampler.sample_ids(rng)
        boxes = ds.annotation(seq).boxes
        expected = pairs.processing([ds.frame(seq, i) for i in template_ids], [boxes[i] for i in template_ids],
                                    ds.frame(seq, search_id), boxes[search_id], rng)
        sample = pairs[index]
        assert all(np.array_equal(sample[k].numpy(), expected[k].numpy()) for k in sample)


def test_pasting_on_puts_another_target_into_the_search_crop(tmp_path):
    dataset = OTBFolders(_otb_root(tmp_path))
    cfg = DataConfig(max_gap=10, grayscale_prob=0.0, brightness_jitter=0.0, image_flip_prob=0.0,
                     joint_flip_prob=0.0, distractor_paste_prob=1.0)
    pairs = PairDataset(PairSampler([dataset], [1.0], cfg), Processing(cfg, 64, 128), 3, 20)
    mean = np.array([0.485, 0.456, 0.406]) * 255
    std = np.array([0.229, 0.224, 0.225]) * 255
    foreign = 0
    for index in range(10):
        sample = pairs[index]
        search = sample["search"].numpy().transpose(1, 2, 0) * std + mean
        dominant = search.argmax(axis=2)[search.max(axis=2) > 200]  # the saturated channel of each vivid pixel
        foreign += len(set(dominant.tolist())) >= 2  # the target's colour and another sequence's
        heat = sample["heatmap"].numpy()
        x, y, w, h = sample["search_box"].numpy()
        cy, cx = np.unravel_index(heat.argmax(), heat.shape)
        assert abs(cx / 8 - (x + w / 2)) <= 1 / 16 + 1e-6 and abs(cy / 8 - (y + h / 2)) <= 1 / 16 + 1e-6  # the target
    assert foreign >= 8
    # a dataset kind outside distractor_paste_kinds gets nothing pasted and draws nothing for it
    other_kinds = dataclasses.replace(cfg, distractor_paste_kinds=("got10k",))
    off = dataclasses.replace(cfg, distractor_paste_prob=0.0)
    a, b = (PairDataset(PairSampler([dataset], [1.0], c), Processing(c, 64, 128), 3, 20) for c in (other_kinds, off))
    assert all(np.array_equal(a[i]["search"].numpy(), b[i]["search"].numpy()) for i in range(3))
    assert not np.array_equal(pairs[0]["search"].numpy(), b[0]["search"].numpy())


def test_bad_paste_settings_are_refused():
    with pytest.raises(ValueError, match="distractor_paste_prob"):
        DataConfig(distractor_paste_prob=1.5)
    with pytest.raises(ValueError, match="distractor_paste_scale"):
        DataConfig(distractor_paste_scale=(0.0, 2.0))


def test_a_grey_sample_gets_a_grey_distractor(tmp_path):
    dataset = OTBFolders(_otb_root(tmp_path))
    cfg = DataConfig(max_gap=10, grayscale_prob=1.0, distractor_paste_prob=1.0)
    pairs = PairDataset(PairSampler([dataset], [1.0], cfg), Processing(cfg, 64, 128), 3, 20)
    mean = np.array([0.485, 0.456, 0.406]) * 255
    std = np.array([0.229, 0.224, 0.225]) * 255
    for index in range(5):
        search = pairs[index]["search"].numpy().transpose(1, 2, 0) * std + mean
        assert np.abs(search - search.mean(axis=2, keepdims=True)).max() < 1.0  # no colour anywhere
