"""OTB-style folders for training, as in the sot-train set that the demo training configs read:
`<root>/<seq>/img/*.jpg` and `groundtruth_rect.txt` (x,y,w,h, 0-based; commas, tabs or spaces).
A row of zeros or NaN means the target is absent in that frame; frame i is the i-th image in sorted order. The layout
itself is read by tracker.frame_folders, which evaluation's OTB benchmarks share."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tracker.base import valid_boxes
from tracker.frame_folders import DatasetLayoutError, otb_boxes, otb_frames, otb_sequence_names, read_rgb, require_dir

from .base import SequenceAnnotation, SequenceDataset


class OTBFolders(SequenceDataset):
    name = "otb"

    def __init__(self, root: str | Path, sequences: list[str] | None = None, exclude: list[str] | None = None,
                 cache_size: int = 256) -> None:
        super().__init__(cache_size)
        self.root = require_dir(Path(root), "OTB-style root")
        names = sequences or otb_sequence_names(self.root)
        excluded = set(exclude or [])
        unknown = sorted(excluded - set(names)) if not sequences else []
        if unknown:
            raise DatasetLayoutError(f"OTB-style: excluded sequences not found under {self.root}: {unknown}")
        self.sequences = [n for n in names if n not in excluded]
        if not self.sequences:
            raise DatasetLayoutError(f"OTB-style: every sequence under {self.root} is excluded")
        self._frames: dict[int, list[Path]] = {}

    def __len__(self) -> int:
        return len(self.sequences)

    def sequence_name(self, index: int) -> str:
        return self.sequences[index]

    def frame_files(self, index: int) -> list[Path]:
        if index not in self._frames:
            self._frames[index] = otb_frames(self.root, self.sequences[index])
        return self._frames[index]

    def _load_annotation(self, index: int) -> SequenceAnnotation:
        boxes = otb_boxes(self.root, self.sequences[index])
        files = self.frame_files(index)
        if len(files) != len(boxes):
            raise DatasetLayoutError(f"{self.root / self.sequences[index]}: {len(files)} frames but "
                                     f"{len(boxes)} ground-truth rows")
        return SequenceAnnotation(boxes, valid_boxes(boxes))

    def frame(self, index: int, frame_id: int) -> np.ndarray:
        return read_rgb(self.frame_files(index)[frame_id])
