"""The interface every training dataset offers the sampler, and shared reading helpers.

A dataset is a list of sequences. Annotations are read per sequence on demand (and a few
hundred kept in an LRU cache); frames are decoded only when a sample needs them, so no
reader ever holds a whole dataset in memory.
"""

from __future__ import annotations

import abc
import functools
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tracker.errors import StatrackError


class DatasetLayoutError(StatrackError, RuntimeError):
    """The files on disk do not have the layout this reader expects; the message names the path."""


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


def require_dir(path: Path, what: str) -> Path:
    if not path.is_dir():
        raise DatasetLayoutError(f"{what}: expected a folder at {path}")
    return path


def read_boxes(path: Path) -> np.ndarray:
    """x,y,w,h rows separated by commas, tabs or spaces; 'NaN' entries become NaN."""
    if not path.is_file():
        raise DatasetLayoutError(f"annotation file missing: {path}")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace("\t", " ").split()
        if len(parts) != 4:
            raise DatasetLayoutError(f"{path}:{number}: expected 4 numbers (x,y,w,h), got {line!r}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise DatasetLayoutError(f"{path}:{number}: not numbers: {line!r}") from None
    if not rows:
        raise DatasetLayoutError(f"annotation file is empty: {path}")
    return np.asarray(rows, dtype=np.float64)


def read_flags(path: Path, count: int) -> np.ndarray:
    """One integer per line or comma-separated on one line (LaSOT); as an int array of `count`."""
    if not path.is_file():
        raise DatasetLayoutError(f"label file missing: {path}")
    values = [int(float(v)) for v in path.read_text().replace(",", " ").split()]
    if len(values) != count:
        raise DatasetLayoutError(f"{path}: {len(values)} labels for {count} frames")
    return np.asarray(values, dtype=np.int64)


def valid_boxes(boxes: np.ndarray) -> np.ndarray:
    return np.isfinite(boxes).all(axis=1) & (boxes[:, 2] > 0) & (boxes[:, 3] > 0)


def read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DatasetLayoutError(f"cannot read image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
