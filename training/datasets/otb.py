"""OTB-style folders, as in `../shared/data/sot-train/`: `<root>/<seq>/img/*.jpg` and
`groundtruth_rect.txt` (x,y,w,h; commas, tabs or spaces). A row of zeros or NaN means the
target is absent in that frame; frame i is the i-th image in sorted order."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .base import DatasetLayoutError, SequenceAnnotation, SequenceDataset, read_boxes, read_rgb, require_dir, valid_boxes

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


class OTBFolders(SequenceDataset):
    name = "otb"

    def __init__(self, root: str | Path, sequences: list[str] | None = None, exclude: list[str] | None = None,
                 cache_size: int = 256) -> None:
        super().__init__(cache_size)
        self.root = require_dir(Path(root), "OTB-style root")
        names = sequences or sorted(p.name for p in self.root.iterdir()
                                    if p.is_dir() and (p / "groundtruth_rect.txt").is_file())
        excluded = set(exclude or [])
        unknown = sorted(excluded - set(names)) if not sequences else []
        if unknown:
            raise DatasetLayoutError(f"OTB-style: excluded sequences not found under {self.root}: {unknown}")
        self.sequences = [n for n in names if n not in excluded]
        if not self.sequences:
            raise DatasetLayoutError(f"OTB-style: no <seq>/groundtruth_rect.txt folders under {self.root}")
        self._frames: dict[int, list[Path]] = {}

    def __len__(self) -> int:
        return len(self.sequences)

    def sequence_name(self, index: int) -> str:
        return self.sequences[index]

    def frame_files(self, index: int) -> list[Path]:
        if index not in self._frames:
            img = require_dir(self.root / self.sequences[index] / "img", "OTB-style frame folder")
            self._frames[index] = sorted(p for p in img.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        return self._frames[index]

    def _load_annotation(self, index: int) -> SequenceAnnotation:
        boxes = read_boxes(self.root / self.sequences[index] / "groundtruth_rect.txt")
        files = self.frame_files(index)
        if len(files) != len(boxes):
            raise DatasetLayoutError(f"{self.root / self.sequences[index]}: {len(files)} frames but "
                                     f"{len(boxes)} ground-truth rows")
        return SequenceAnnotation(boxes, valid_boxes(boxes))

    def frame(self, index: int, frame_id: int) -> np.ndarray:
        return read_rgb(self.frame_files(index)[frame_id])
