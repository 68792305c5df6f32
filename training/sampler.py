"""Template/search pair sampling (OSTrack `TrackingSampler`, causal mode; SpikeFET's variant of it).

Per sample: a dataset by the mixing weights, a sequence uniformly, a visible base frame, a
second template within `max_gap` before it (OSTrack) or after it (SpikeFET), and a search
frame within `max_gap` after the first template; the gap grows by 5 until a frame is found.
Image datasets repeat their one image. Every sample is a pure function of (seed, index), so
runs are reproducible with any number of loader workers and resume exactly.
"""

from __future__ import annotations

import logging
from typing import Iterator

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from .config import DataConfig
from .datasets.base import SequenceDataset
from .distractors import donor_patch
from .processing import Processing

log = logging.getLogger(__name__)

NUM_TEMPLATES = 2
NUM_SEARCH = 1
MIN_SEQUENCE_FRAMES = 20


class SamplingError(RuntimeError):
    pass


def _visible_ids(visible: np.ndarray, rng: np.random.Generator, count: int, lo: int, hi: int) -> list[int] | None:
    """`count` visible frame ids in [lo, hi), with replacement, or None if there are none."""
    lo, hi = max(lo, 0), min(hi, len(visible))
    candidates = np.flatnonzero(visible[lo:hi]) + lo if hi > lo else np.array([], dtype=int)
    if candidates.size == 0:
        return None
    return [int(v) for v in rng.choice(candidates, size=count, replace=True)]


class PairSampler:
    def __init__(self, datasets: list[SequenceDataset], weights: list[float], cfg: DataConfig) -> None:
        if not datasets or len(datasets) != len(weights):
            raise SamplingError("need at least one dataset and one weight per dataset")
        total = float(sum(weights))
        if total <= 0 or min(weights) < 0:
            raise SamplingError(f"dataset weights must be non-negative and not all zero, got {weights}")
        self.datasets = datasets
        self.probabilities = np.asarray(weights, dtype=np.float64) / total
        self.cfg = cfg

    def _usable(self, dataset: SequenceDataset, index: int) -> bool:
        anno = dataset.annotation(index)
        if dataset.is_image_dataset:
            return bool(anno.visible[0])
        return len(anno) >= MIN_SEQUENCE_FRAMES and int(anno.visible.sum()) > 2 * (NUM_TEMPLATES + NUM_SEARCH)

    def sample_ids(self, rng: np.random.Generator, max_tries: int = 100) -> tuple[SequenceDataset, int, list[int], int]:
        """(dataset, sequence index, template frame ids (earliest first), search frame id)."""
        for _ in range(max_tries):
            dataset = self.datasets[int(rng.choice(len(self.datasets), p=self.probabilities))]
            seq = int(rng.integers(len(dataset)))
            if not self._usable(dataset, seq):
                continue
            if dataset.is_image_dataset:
                return dataset, seq, [0] * NUM_TEMPLATES, 0
            visible = dataset.annotation(seq).visible
            ids = self._causal(visible, rng)
            if ids is not None:
                return dataset, seq, ids[0], ids[1]
        raise SamplingError(f"no usable sequence found in {max_tries} tries; sequences need >= {MIN_SEQUENCE_FRAMES} "
                            f"frames and > {2 * (NUM_TEMPLATES + NUM_SEARCH)} visible ones")

    def _causal(self, visible: np.ndarray, rng: np.random.Generator) -> tuple[list[int], int] | None:
        n = len(visible)
        gap = self.cfg.max_gap
        for extra in range(0, 5 * 40, 5):
            base = _visible_ids(visible, rng, 1, NUM_TEMPLATES - 1, n - NUM_SEARCH)
            if base is None:
                return None
            b = base[0]
            if self.cfg.second_template == "before":
                other = _visible_ids(visible, rng, 1, b - gap - extra, b)
            else:
                other = _visible_ids(visible, rng, 1, b, b + gap + extra)
            if other is None:
                continue
            templates = sorted([b, other[0]])
            search = _visible_ids(visible, rng, 1, templates[0] + 1, templates[0] + gap + extra + 1)
            if search is not None:
                return templates, search[0]
        return None


class PairDataset(Dataset):
    """Index -> one processed training sample; index i always gives the same sample."""

    def __init__(self, sampler: PairSampler, processing: Processing, seed: int, length: int) -> None:
        self.sampler, self.processing, self.seed, self.length = sampler, processing, seed, length

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, int(index)])
        for _ in range(100):
            dataset, seq, template_ids, search_id = self.sampler.sample_ids(rng)
            boxes = dataset.annotation(seq).boxes
            templates = [dataset.frame(seq, i) for i in template_ids]
            search = dataset.frame(seq, search_id)
            distractor = self._distractor(dataset, seq, rng)
            sample = self.processing(templates, [boxes[i] for i in template_ids], search, boxes[search_id], rng,
                                     distractor)
            if sample is not None:
                return sample
        raise SamplingError(f"100 consecutive samples were rejected at index {index} (targets leaving the crop?)")

    def _distractor(self, dataset: SequenceDataset, seq: int, rng: np.random.Generator) -> np.ndarray | None:
        """Another sequence's target to paste beside this sample's, when the recipe asks for one
        (DataConfig.distractor_paste_prob); draws nothing when it does not."""
        cfg = self.processing.cfg
        if cfg.distractor_paste_prob <= 0 or dataset.name not in cfg.distractor_paste_kinds:
            return None
        if rng.uniform() >= cfg.distractor_paste_prob:
            return None
        return donor_patch(dataset, seq, rng)


class StepBatchSampler(Sampler[list[int]]):
    """Batches of sample indices for steps start..stop-1: step s on rank r of W takes
    indices ((s * W + r) * B) .. + B - 1, so every rank sees different samples and a resumed
    run continues exactly where it stopped."""

    def __init__(self, start_step: int, stop_step: int, batch_size: int, rank: int = 0, world_size: int = 1) -> None:
        self.start, self.stop, self.batch = start_step, stop_step, batch_size
        self.rank, self.world = rank, world_size

    def __len__(self) -> int:
        return max(self.stop - self.start, 0)

    def __iter__(self) -> Iterator[list[int]]:
        for step in range(self.start, self.stop):
            first = (step * self.world + self.rank) * self.batch
            yield list(range(first, first + self.batch))
