"""Sequences rendered by sim_bridge's camera, for training and benchmarks."""

import numpy as np

from training.config import DataConfig, DatasetSpec
from training.datasets.benchmarks import rendered_sequences
from training.datasets.registry import build_dataset
from training.processing import Processing
from training.sampler import PairDataset, PairSampler


def test_frames_are_deterministic_in_any_order_and_boxes_cover_the_target():
    ds = build_dataset(DatasetSpec("rendered", count=3, first_seed=40, frames=24))
    a = ds.frame(1, 10)
    ds.frame(1, 3)
    b = build_dataset(DatasetSpec("rendered", count=3, first_seed=40, frames=24)).frame(1, 10)
    assert np.array_equal(a, b)
    anno = ds.annotation(1)
    assert anno.visible.any() and np.isfinite(anno.boxes[anno.visible]).all()
    x, y, w, h = anno.boxes[np.flatnonzero(anno.visible)[0]]
    assert 0 <= x < 320 and 0 <= y < 240 and w > 2 and h > 2


def test_pairs_sample_from_rendered_sequences():
    ds = build_dataset(DatasetSpec("rendered", count=2, first_seed=60, frames=30))
    pairs = PairDataset(PairSampler([ds], [1.0], DataConfig(max_gap=10)), Processing(DataConfig(), 64, 128), 0, 10)
    sample = pairs[0]
    assert sample["search"].shape == (3, 128, 128) and float(sample["heatmap"].max()) == 1.0


def test_rendered_benchmark_masks_invisible_frames():
    seq = rendered_sequences([70], frames=12)[0]
    assert len(seq) == 12 and seq.frame(5).shape == (240, 320, 3)
    assert np.isfinite(seq.ground_truth).all(axis=1).sum() >= 1
