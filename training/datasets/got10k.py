"""GOT-10k (Huang et al.): `<root>/train/list.txt`, one folder per sequence with `00000001.jpg...`,
`groundtruth.txt` (x,y,w,h), `absence.label` (1 = absent) and `cover.label` (0-8, 0 = fully
covered). A frame is visible when not absent, cover > 0 and the box has area (pytracking)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tracker.base import valid_boxes
from tracker.frame_folders import DatasetLayoutError, read_boxes, read_rgb, require_dir

from .base import SequenceAnnotation, SequenceDataset, read_flags


class GOT10k(SequenceDataset):
    name = "got10k"

    def __init__(self, root: str | Path, split: str = "train", sequence_list: str | Path | None = None,
                 cache_size: int = 256) -> None:
        super().__init__(cache_size)
        self.root = require_dir(Path(root) / split, "GOT-10k split folder")
        list_file = Path(sequence_list) if sequence_list else self.root / "list.txt"
        if list_file.is_file():
            self.sequences = [line.strip() for line in list_file.read_text().splitlines() if line.strip()]
        else:
            self.sequences = sorted(p.name for p in self.root.iterdir() if p.is_dir())
        if not self.sequences:
            raise DatasetLayoutError(f"GOT-10k: no sequences under {self.root}")
        missing = [s for s in self.sequences[:5] if not (self.root / s).is_dir()]
        if missing:
            raise DatasetLayoutError(f"GOT-10k: sequences listed in {list_file} are missing: {missing}")

    def __len__(self) -> int:
        return len(self.sequences)

    def sequence_name(self, index: int) -> str:
        return self.sequences[index]

    def _load_annotation(self, index: int) -> SequenceAnnotation:
        folder = self.root / self.sequences[index]
        boxes = read_boxes(folder / "groundtruth.txt")
        absent = read_flags(folder / "absence.label", len(boxes)).astype(bool)
        cover = read_flags(folder / "cover.label", len(boxes))
        return SequenceAnnotation(boxes, ~absent & (cover > 0) & valid_boxes(boxes))

    def frame(self, index: int, frame_id: int) -> np.ndarray:
        return read_rgb(self.root / self.sequences[index] / f"{frame_id + 1:08d}.jpg")
