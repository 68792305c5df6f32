"""The interface every training dataset offers the sampler, and the helpers its readers share.

A dataset is a list of sequences. Annotations are read per sequence on demand (and a few
hundred kept in an LRU cache); frames are decoded only when a sample needs them, so no
reader ever holds a whole dataset in memory.
"""

from __future__ import annotations

import abc
import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.frame_folders import DatasetLayoutError


@dataclass(frozen=True)
class SequenceAnnotation:
    """boxes: [N, 4] x, y, w, h (0-based pixels); visible: [N] bool (frames usable for training)."""

    boxes: np.ndarray
    visible: np.ndarray

    def __post_init__(self) -> None:
        if self.boxes.ndim != 2 or self.boxes.shape[1] != 4 or len(self.visible) != len(self.boxes):
            raise ValueError(f"annotation shapes do not match: boxes {self.boxes.shape}, visible {self.visible.shape}")

    def __len__(self) -> int:
        return len(self.boxes)


class SequenceDataset(abc.ABC):
    """A list of sequences; subclasses say how their layout stores names, boxes and frames."""

    name: str = "dataset"
    is_image_dataset: bool = False  # one-frame "sequences" (COCO): the sampler repeats the image

    def __init__(self, cache_size: int = 256) -> None:
        self.annotation = functools.lru_cache(maxsize=cache_size)(self._load_annotation)

    @abc.abstractmethod
    def __len__(self) -> int: ...

    @abc.abstractmethod
    def sequence_name(self, index: int) -> str: ...

    @abc.abstractmethod
    def _load_annotation(self, index: int) -> SequenceAnnotation: ...

    @abc.abstractmethod
    def frame(self, index: int, frame_id: int) -> np.ndarray:
        """[H, W, 3] uint8 RGB."""


def read_flags(path: Path, count: int) -> np.ndarray:
    """One integer per line or comma-separated on one line (LaSOT); as an int array of `count`."""
    if not path.is_file():
        raise DatasetLayoutError(f"label file missing: {path}")
    values = [int(float(v)) for v in path.read_text().replace(",", " ").split()]
    if len(values) != count:
        raise DatasetLayoutError(f"{path}: {len(values)} labels for {count} frames")
    return np.asarray(values, dtype=np.int64)
