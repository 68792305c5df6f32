"""Shared, seeded helpers for the test suite."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tracker.bench import excite_batchnorm as randomize_batchnorm  # noqa: F401  (shared with the benchmark)

torch.set_num_threads(min(2, torch.get_num_threads()))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def textured_frame(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    return rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
