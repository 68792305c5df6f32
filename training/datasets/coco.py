"""COCO 2017 (Lin et al.): `annotations/instances_train2017.json` and the images in
`train2017/` (or `images/train2017/`, pytracking's layout). Every non-crowd object with a
box of area becomes a one-frame sequence that the sampler repeats (OSTrack). Only the
boxes and file names are kept from the JSON, not the segmentations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tracker.frame_folders import DatasetLayoutError, read_rgb, require_dir

from .base import SequenceAnnotation, SequenceDataset


class COCO17(SequenceDataset):
    name = "coco"
    is_image_dataset = True

    def __init__(self, root: str | Path, split: str = "train2017", min_area: float = 0.0,
                 cache_size: int = 256) -> None:
        super().__init__(cache_size)
        root = require_dir(Path(root), "COCO root")
        ann_file = root / "annotations" / f"instances_{split}.json"
        if not ann_file.is_file():
            raise DatasetLayoutError(f"COCO: annotation file missing: {ann_file}")
        for candidate in (root / split, root / "images" / split):
            if candidate.is_dir():
                self.image_dir = candidate
                break
        else:
            raise DatasetLayoutError(f"COCO: image folder missing: {root / split} (or {root / 'images' / split})")
        try:
            data = json.loads(ann_file.read_text())
            files = {img["id"]: img["file_name"] for img in data["images"]}
            objects = [(a["image_id"], a["bbox"]) for a in data["annotations"]
                       if not a.get("iscrowd", 0) and a["bbox"][2] > 0 and a["bbox"][3] > 0
                       and a["bbox"][2] * a["bbox"][3] > min_area]
        except (json.JSONDecodeError, KeyError, TypeError, IndexError) as exc:
            raise DatasetLayoutError(f"COCO: {ann_file} is not a COCO instances file: {exc}") from None
        if not objects:
            raise DatasetLayoutError(f"COCO: no usable object boxes in {ann_file}")
        self.files = files
        self.image_ids = np.array([o[0] for o in objects], dtype=np.int64)
        self.boxes = np.array([o[1] for o in objects], dtype=np.float64)

    def __len__(self) -> int:
        return len(self.image_ids)

    def sequence_name(self, index: int) -> str:
        return f"{self.image_ids[index]}_{index}"

    def _load_annotation(self, index: int) -> SequenceAnnotation:
        return SequenceAnnotation(self.boxes[index:index + 1].copy(), np.ones(1, dtype=bool))

    def frame(self, index: int, frame_id: int) -> np.ndarray:
        return read_rgb(self.image_dir / self.files[int(self.image_ids[index])])
