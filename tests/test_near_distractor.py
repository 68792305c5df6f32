"""Training sequences with a look-alike beside the target: the distractor stays near the target,
looks like it without being identical, and sequences without one (the benchmarks) are unchanged."""

import numpy as np
import pytest

from training.config import DatasetSpec
from training.datasets.registry import build_dataset
from training.datasets.synthetic import SyntheticDataset, SyntheticSequence


def test_the_target_and_the_free_sequence_are_untouched():
    plain, near = SyntheticSequence(17, frames=30), SyntheticSequence(17, frames=30, near_distractor=True)
    assert np.array_equal(plain.boxes, near.boxes)
    assert np.array_equal(plain.frame(5), SyntheticSequence(17, frames=30).frame(5))
    assert not np.array_equal(plain.frame(5), near.frame(5))


def test_the_look_alike_shadows_the_target_at_one_to_three_sizes():
    def gaps(near: bool) -> np.ndarray:
        scenes = [SyntheticSequence(seed, frames=60, near_distractor=near)._scene for seed in range(8)]
        return np.concatenate([np.linalg.norm(sc["distractors"] - sc["centres"], axis=1) / sc["sizes"].mean(axis=1)
                               for sc in scenes])

    near, free = gaps(True), gaps(False)
    assert near.min() >= 0.65 and near.max() <= 2.85, (near.min(), near.max())
    assert np.mean(free <= 2.85) < 0.5  # the free one is mostly out of a 4x search region


def test_the_look_alike_resembles_the_target_without_being_it():
    for seed in range(5):
        scene = SyntheticSequence(seed, frames=10, near_distractor=True)._scene
        target, look_alike, other = (scene[k].astype(float) for k in ("patch", "distractor_patch", "patch_b"))
        assert np.abs(target - look_alike).mean() > 3.0
        assert np.abs(target - look_alike).mean() < 0.7 * np.abs(target - other).mean()


def test_the_dataset_fraction_is_honoured_and_checked():
    ds = build_dataset(DatasetSpec("synthetic", count=200, first_seed=1000, frames=10, near_distractor=0.5))
    share = np.mean([ds._sequence(i).near_distractor for i in range(len(ds))])
    assert 0.4 < share < 0.6
    none = SyntheticDataset(count=50, frames=10)
    assert not any(none._sequence(i).near_distractor for i in range(50))
    with pytest.raises(ValueError, match="near_distractor"):
        SyntheticDataset(count=5, near_distractor=1.5)
