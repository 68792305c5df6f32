"""TrackingNet (Mueller et al.): `<root>/TRAIN_<k>/frames/<video>/<i>.jpg` (numbered from 0)
and `<root>/TRAIN_<k>/anno/<video>.txt` (x,y,w,h per frame). Visible = box with area."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tracker.base import valid_boxes
from tracker.frame_folders import DatasetLayoutError, read_boxes, read_rgb, require_dir

from .base import SequenceAnnotation, SequenceDataset


class TrackingNet(SequenceDataset):
    name = "trackingnet"

    def __init__(self, root: str | Path, chunks: list[int] | None = None, cache_size: int = 256) -> None:
        super().__init__(cache_size)
        self.root = require_dir(Path(root), "TrackingNet root")
        if chunks is None:
            chunks = sorted(int(p.name.split("_")[1]) for p in self.root.glob("TRAIN_*") if p.is_dir()
                            and p.name.split("_")[1].isdigit())
        if not chunks:
            raise DatasetLayoutError(f"TrackingNet: no TRAIN_<k> folders under {self.root}")
        self.sequences: list[tuple[int, str]] = []
        for k in chunks:
            anno = require_dir(self.root / f"TRAIN_{k}" / "anno", "TrackingNet annotation folder")
            require_dir(self.root / f"TRAIN_{k}" / "frames", "TrackingNet frames folder")
            self.sequences += [(k, p.stem) for p in sorted(anno.glob("*.txt"))]
        if not self.sequences:
            raise DatasetLayoutError(f"TrackingNet: no anno/*.txt files under {self.root}")

    def __len__(self) -> int:
        return len(self.sequences)

    def sequence_name(self, index: int) -> str:
        return self.sequences[index][1]

    def _load_annotation(self, index: int) -> SequenceAnnotation:
        chunk, video = self.sequences[index]
        boxes = read_boxes(self.root / f"TRAIN_{chunk}" / "anno" / f"{video}.txt")
        return SequenceAnnotation(boxes, valid_boxes(boxes))

    def frame(self, index: int, frame_id: int) -> np.ndarray:
        chunk, video = self.sequences[index]
        return read_rgb(self.root / f"TRAIN_{chunk}" / "frames" / video / f"{frame_id}.jpg")
