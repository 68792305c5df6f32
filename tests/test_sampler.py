"""Pair sampling: causal frame order, visible frames only, determinism by index, rank split."""

import dataclasses

import numpy as np
import pytest

from training.config import DataConfig
from training.datasets.base import SequenceAnnotation, SequenceDataset
from training.datasets.synthetic import SyntheticDataset
from training.processing import Processing
from training.sampler import PairDataset, PairSampler, SamplingError, StepBatchSampler


class BoxesOnly(SequenceDataset):
    """A real SequenceDataset whose frames are plain arrays: the sampler only reads annotations."""

    def __init__(self, visible, image=False):
        super().__init__()
        self.visible = np.asarray(visible, bool)
        self.is_image_dataset = image

    def __len__(self):
        return 1

    def sequence_name(self, index):
        return "seq"

    def _load_annotation(self, index):
        return SequenceAnnotation(np.tile([10.0, 10.0, 20.0, 20.0], (len(self.visible), 1)), self.visible)

    def frame(self, index, frame_id):
        return np.full((64, 64, 3), frame_id % 256, np.uint8)


CFG = DataConfig(max_gap=5)


def test_templates_before_search_within_the_gap_and_visible_only():
    visible = np.ones(60, bool)
    visible[::3] = False
    sampler = PairSampler([BoxesOnly(visible)], [1.0], CFG)
    rng = np.random.default_rng(0)
    for _ in range(300):
        _, _, templates, search = sampler.sample_ids(rng)
        assert templates[0] <= templates[1] and search > templates[0]
        assert all(visible[i] for i in (*templates, search))
        assert templates[1] - templates[0] <= 5 + 5 * 40 and search - templates[0] <= 5 + 5 * 40


def test_second_template_after_the_base_when_configured():
    sampler = PairSampler([BoxesOnly(np.ones(60, bool))], [1.0], dataclasses.replace(CFG, second_template="after"))
    rng = np.random.default_rng(1)
    assert any(sampler.sample_ids(rng)[2][1] > sampler.sample_ids(rng)[2][0] for _ in range(50))


def test_image_datasets_repeat_their_one_frame_and_short_sequences_are_refused():
    sampler = PairSampler([BoxesOnly([True], image=True)], [1.0], CFG)
    _, _, templates, search = sampler.sample_ids(np.random.default_rng(0))
    assert templates == [0, 0] and search == 0
    with pytest.raises(SamplingError, match="no usable sequence"):
        PairSampler([BoxesOnly(np.ones(10, bool))], [1.0], CFG).sample_ids(np.random.default_rng(0), max_tries=5)


def test_mixing_weights_choose_datasets_in_proportion():
    a, b = BoxesOnly(np.ones(30, bool)), BoxesOnly(np.ones(30, bool))
    sampler = PairSampler([a, b], [3.0, 1.0], CFG)
    rng = np.random.default_rng(2)
    picks = [sampler.sample_ids(rng)[0] is a for _ in range(2000)]
    assert 0.7 < np.mean(picks) < 0.8


def test_samples_are_a_function_of_their_index():
    ds = SyntheticDataset(count=5, frames=30)
    pairs = PairDataset(PairSampler([ds], [1.0], DataConfig(max_gap=10)), Processing(DataConfig(), 64, 128), 7, 100)
    a, b, c = pairs[3], pairs[3], pairs[4]
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    assert not np.array_equal(a["search"].numpy(), c["search"].numpy())


def test_step_batches_are_disjoint_across_ranks_and_resume_where_they_stopped():
    full = list(StepBatchSampler(0, 4, 3, rank=0, world_size=2)) + list(StepBatchSampler(0, 4, 3, rank=1, world_size=2))
    flat = [i for batch in full for i in batch]
    assert len(flat) == len(set(flat)) == 24
    assert list(StepBatchSampler(2, 4, 3)) == list(StepBatchSampler(0, 4, 3))[2:]
