"""LaSOT (Fan et al.): `<root>/<class>/<class>-<n>/img/00000001.jpg...`, `groundtruth.txt`
(x,y,w,h, 1-based pixels as published), `full_occlusion.txt` and `out_of_view.txt`
(comma-separated 0/1 on one line). Visible = neither occluded nor out of view, box with area."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tracker.base import valid_boxes
from tracker.frame_folders import DatasetLayoutError, read_boxes, read_rgb, require_dir

from .base import SequenceAnnotation, SequenceDataset, read_flags


class LaSOT(SequenceDataset):
    name = "lasot"

    def __init__(self, root: str | Path, sequences: list[str] | None = None, cache_size: int = 256) -> None:
        super().__init__(cache_size)
        self.root = require_dir(Path(root), "LaSOT root")
        if sequences is None:
            sequences = sorted(f"{c.name}/{s.name}" for c in self.root.iterdir() if c.is_dir()
                               for s in c.iterdir() if s.is_dir() and s.name.startswith(c.name + "-"))
        else:  # names like "airplane-1" live in the class folder "airplane"
            sequences = [s if "/" in s else f"{s.rsplit('-', 1)[0]}/{s}" for s in sequences]
        if not sequences:
            raise DatasetLayoutError(f"LaSOT: no <class>/<class>-<n> sequence folders under {self.root}")
        self.sequences = sequences

    def __len__(self) -> int:
        return len(self.sequences)

    def sequence_name(self, index: int) -> str:
        return self.sequences[index].split("/")[-1]

    def _load_annotation(self, index: int) -> SequenceAnnotation:
        folder = require_dir(self.root / self.sequences[index], "LaSOT sequence")
        boxes = read_boxes(folder / "groundtruth.txt")
        boxes[:, :2] -= 1.0  # published boxes are 1-based (MATLAB); ours are 0-based
        occluded = read_flags(folder / "full_occlusion.txt", len(boxes)).astype(bool)
        out_of_view = read_flags(folder / "out_of_view.txt", len(boxes)).astype(bool)
        return SequenceAnnotation(boxes, ~occluded & ~out_of_view & valid_boxes(boxes))

    def frame(self, index: int, frame_id: int) -> np.ndarray:
        return read_rgb(self.root / self.sequences[index] / "img" / f"{frame_id + 1:08d}.jpg")
