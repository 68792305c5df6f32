"""Build a dataset from its `DatasetSpec` (the `data.datasets` list of a training config)."""

from __future__ import annotations

from pathlib import Path

from tracker.config import ConfigError

from ..config import DatasetSpec
from .base import SequenceDataset
from .coco import COCO17
from .got10k import GOT10k
from .lasot import LaSOT
from .otb import OTBFolders
from .synthetic import SyntheticDataset
from .trackingnet import TrackingNet

KINDS = ("got10k", "lasot", "trackingnet", "coco", "otb", "synthetic", "rendered")


def build_dataset(spec: DatasetSpec) -> SequenceDataset:
    if spec.kind not in KINDS:
        raise ConfigError(f"unknown dataset kind {spec.kind!r}; known: {', '.join(KINDS)}")
    if spec.kind == "synthetic":
        return SyntheticDataset(count=spec.count, first_seed=spec.first_seed, frames=spec.frames,
                                near_distractor=spec.near_distractor)
    if spec.kind == "rendered":
        from .rendered import RenderedDataset  # sim_bridge's world and camera

        return RenderedDataset(count=spec.count, first_seed=spec.first_seed, frames=spec.frames)
    if not spec.root:
        raise ConfigError(f"dataset {spec.kind} needs a root folder (data.datasets[].root)")
    root = Path(spec.root).expanduser()
    if spec.kind == "got10k":
        return GOT10k(root, split=spec.split or "train", sequence_list=spec.sequence_list)
    if spec.kind == "lasot":
        return LaSOT(root, sequences=list(spec.sequences) if spec.sequences else None)
    if spec.kind == "trackingnet":
        return TrackingNet(root)
    if spec.kind == "coco":
        return COCO17(root, split=spec.split or "train2017")
    return OTBFolders(root, sequences=list(spec.sequences) if spec.sequences else None, exclude=list(spec.exclude))
