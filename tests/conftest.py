"""Shared, seeded helpers for the test suite."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from tracker.bench import excite_batchnorm as randomize_batchnorm  # noqa: F401  (shared with the benchmark)

from tracker.threads import default_threads, threads_per_worker  # noqa: E402

# The product's rule (one thread less than the cores, at least one), shared among the suite's
# parallel workers (`make test` runs pytest-xdist): tests start simulator and companion processes
# beside this one, and two OpenMP threads spinning beside them on two cores make a flight or a
# replay many times slower.
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
torch.set_num_threads(min(threads_per_worker(default_threads(), _WORKERS), torch.get_num_threads()))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def textured_frame(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    return rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The `slow` tests (flights, training) first, in their collected order: with the suite's two
    workers a long flight picked up last would run alone at the end while the other worker idles."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
