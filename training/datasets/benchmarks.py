"""Evaluation benchmarks in their published layouts, all converted once to one box convention:
0-based pixel (x, y, w, h), (x, y) the top-left corner. Benchmarks annotated with the MATLAB
toolkits (OTB, UAV123, DTB70, UAVDT, VisDrone, UAVTrack112) are 1-based and are shifted by -1;
the sot-train folder (the demo training configs' data) is already 0-based. Missing targets (NaN rows,
all-zero rows) stay NaN here and are excluded from scoring, as the standard toolkits do.

Layouts:
  otb / dtb70   <root>/<seq>/img/*.jpg, <seq>/groundtruth_rect.txt
  sot-train     the same, 0-based, rows of 0,0,0,0 = absent
  uav123        <root>/data_seq/UAV123/<video>/*.jpg, <root>/anno/UAV123/<seq>.txt, anno/UAV123/att/<seq>.txt;
                sub-sequences (bird1_1, ...) take their frame range from the toolkit's configSeqs.m
  uav123_10fps  the same with UAV123_10fps;  uav20l: anno/UAV20L with data_seq/UAV123
  visdrone      <root>/sequences/<seq>/img*.jpg, <root>/annotations/<seq>.txt, attributes/<seq>_attr.txt
  uavdt         <root>/<seq>/img*.jpg (or <root>/UAV-benchmark-S/<seq>), anno/<seq>_gt.txt, anno/<seq>_att.txt
  uavtrack112   <root>/data_seq/<seq>/*.jpg, <root>/anno/<seq>.txt, anno/att/<seq>.txt
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tracker.frame_folders import (DatasetLayoutError, image_files, otb_boxes, otb_frames, otb_sequence_names,
                                   read_boxes, read_rgb, require_dir)

from .synthetic import SyntheticSequence

# Attribute names in the order of each benchmark's attribute files.
UAV123_ATTRIBUTES = ("SV", "ARC", "LR", "FM", "FOC", "POC", "OV", "BC", "IV", "VC", "CM", "SOB")
VISDRONE_ATTRIBUTES = ("ARC", "BC", "CM", "FM", "FOC", "IV", "LR", "OV", "POC", "SOB", "SV", "VC")
UAVDT_ATTRIBUTES = ("BC", "CR", "OR", "SO", "IV", "OB", "SV", "LO")


@dataclass
class BenchmarkSequence:
    """Frames come from image files, or from a synthetic renderer (`renderer(i)` -> RGB)."""

    name: str
    frames: list[Path] | None
    ground_truth: np.ndarray  # [N, 4] 0-based x, y, w, h; NaN where the target is missing
    attributes: dict[str, bool] = field(default_factory=dict)
    renderer: object | None = None  # anything with frame(index) -> RGB (SyntheticSequence, RenderedSequence)

    def __post_init__(self) -> None:
        n = len(self.frames) if self.frames is not None else len(self.ground_truth)
        if n != len(self.ground_truth):
            raise DatasetLayoutError(f"{self.name}: {n} frames but {len(self.ground_truth)} boxes")
        if n < 2:
            raise DatasetLayoutError(f"{self.name}: a sequence needs at least 2 frames")
        if self.frames is None and self.renderer is None:
            raise DatasetLayoutError(f"{self.name}: neither frame files nor a renderer")

    def __len__(self) -> int:
        return len(self.ground_truth)

    def frame(self, index: int) -> np.ndarray:
        if self.frames is not None:
            return read_rgb(self.frames[index])
        return self.renderer.frame(index)  # type: ignore[union-attr]


def rendered_sequences(seeds: list[int], frames: int = 120) -> list[BenchmarkSequence]:
    """A benchmark rendered by sim_bridge's world and camera (follow-me views); out-of-view or
    mostly occluded frames have NaN ground truth and are not scored."""
    from .rendered import RenderedSequence

    out = []
    for seed in seeds:
        seq = RenderedSequence(seed, frames)
        anno = seq.annotation
        gt = np.where(anno.visible[:, None], anno.boxes, np.nan)
        out.append(BenchmarkSequence(f"rendered_{seed:06d}", None, gt, {}, renderer=seq))
    return out


def synthetic_sequences(seeds: list[int], frames: int = 120) -> list[BenchmarkSequence]:
    """A synthetic benchmark: one sequence per seed (use seeds never used in training)."""
    out = []
    for seed in seeds:
        seq = SyntheticSequence(seed, frames)
        out.append(BenchmarkSequence(f"synthetic_{seed:06d}", None, seq.boxes.copy(), {}, renderer=seq))
    return out


def _gt(path: Path, one_based: bool) -> np.ndarray:
    return _to_zero_based(read_boxes(path), one_based)


def _to_zero_based(boxes: np.ndarray, one_based: bool) -> np.ndarray:
    boxes[(boxes == 0).all(axis=1)] = np.nan  # 0,0,0,0 = absent
    if one_based:
        boxes[:, :2] -= 1.0
    return boxes


def _attributes(path: Path, names: tuple[str, ...]) -> dict[str, bool]:
    if not path.is_file():
        return {}
    values = [int(float(v)) for v in path.read_text().replace(",", " ").split()]
    if len(values) != len(names):
        raise DatasetLayoutError(f"{path}: {len(values)} attribute flags, expected {len(names)} ({', '.join(names)})")
    return {n: bool(v) for n, v in zip(names, values)}


def otb_sequences(root: Path, one_based: bool = True, names: list[str] | None = None) -> list[BenchmarkSequence]:
    names = names or otb_sequence_names(root)
    return [BenchmarkSequence(n, otb_frames(root, n), _to_zero_based(otb_boxes(root, n), one_based)) for n in names]


_CONFIG_ENTRY = re.compile(
    r"struct\('name','(?P<name>[^']+)','path','(?P<path>[^']+)','startFrame',(?P<start>\d+),"
    r"'endFrame',(?P<end>\d+),'nz',(?P<nz>\d+),'ext','(?P<ext>\w+)'")


def parse_config_seqs(path: Path) -> dict[str, tuple[str, int, int, int, str]]:
    """UAV123 toolkit `configSeqs.m`: name -> (video folder, first frame, last frame, digits, ext)."""
    entries = {}
    for m in _CONFIG_ENTRY.finditer(path.read_text(errors="replace")):
        folder = re.split(r"[\\/]", m["path"].rstrip("\\/"))[-1]
        entries[m["name"]] = (folder, int(m["start"]), int(m["end"]), int(m["nz"]), m["ext"])
    return entries


def uav123_sequences(root: Path, version: str = "UAV123", names: list[str] | None = None) -> list[BenchmarkSequence]:
    root = require_dir(root, "UAV123 root")
    anno = require_dir(root / "anno" / version, f"UAV123 annotation folder ({version})")
    data = require_dir(root / "data_seq" / ("UAV123_10fps" if version == "UAV123_10fps" else "UAV123"),
                       "UAV123 frame folder")
    config_path = next((p for p in (root / "configSeqs.m", root / "anno" / "configSeqs.m") if p.is_file()), None)
    config = parse_config_seqs(config_path) if config_path else {}
    names = names or sorted(p.stem for p in anno.glob("*.txt"))
    sequences = []
    for name in names:
        gt = _gt(anno / f"{name}.txt", one_based=True)
        if name in config:
            folder, start, end, nz, ext = config[name]
            frames = [data / folder / f"{i:0{nz}d}.{ext}" for i in range(start, end + 1)]
        elif (data / name).is_dir():
            frames = image_files(data / name)
        else:
            raise DatasetLayoutError(f"UAV123: no folder {data / name} and no configSeqs.m entry for {name!r} "
                                     f"(sub-sequences need the toolkit's configSeqs.m in {root})")
        frames = frames[: len(gt)]
        sequences.append(BenchmarkSequence(name, frames, gt, _attributes(anno / "att" / f"{name}.txt",
                                                                         UAV123_ATTRIBUTES)))
    return sequences


def visdrone_sequences(root: Path, names: list[str] | None = None) -> list[BenchmarkSequence]:
    root = require_dir(root, "VisDrone-SOT root")
    seqs = require_dir(root / "sequences", "VisDrone-SOT sequences folder")
    anno = require_dir(root / "annotations", "VisDrone-SOT annotations folder")
    names = names or sorted(p.stem for p in anno.glob("*.txt"))
    return [BenchmarkSequence(n, image_files(seqs / n), _gt(anno / f"{n}.txt", True),
                              _attributes(root / "attributes" / f"{n}_attr.txt", VISDRONE_ATTRIBUTES)) for n in names]


def uavdt_sequences(root: Path, names: list[str] | None = None) -> list[BenchmarkSequence]:
    root = require_dir(root, "UAVDT root")
    frames_root = root / "UAV-benchmark-S" if (root / "UAV-benchmark-S").is_dir() else root
    anno = require_dir(root / "anno", "UAVDT annotation folder")
    names = names or sorted(p.name[: -len("_gt.txt")] for p in anno.glob("*_gt.txt"))
    if not names:
        raise DatasetLayoutError(f"UAVDT: no <seq>_gt.txt files in {anno}")
    return [BenchmarkSequence(n, image_files(frames_root / n), _gt(anno / f"{n}_gt.txt", True),
                              _attributes(anno / f"{n}_att.txt", UAVDT_ATTRIBUTES)) for n in names]


def uavtrack112_sequences(root: Path, names: list[str] | None = None) -> list[BenchmarkSequence]:
    root = require_dir(root, "UAVTrack112 root")
    anno = require_dir(root / "anno", "UAVTrack112 annotation folder")
    data = require_dir(root / "data_seq", "UAVTrack112 frame folder")
    names = names or sorted(p.stem for p in anno.glob("*.txt"))
    return [BenchmarkSequence(n, image_files(data / n), _gt(anno / f"{n}.txt", True),
                              _attributes(anno / "att" / f"{n}.txt", UAV123_ATTRIBUTES)) for n in names]


BENCHMARKS = ("otb", "dtb70", "sot-train", "uav123", "uav123_10fps", "uav20l", "visdrone", "visdrone2018",
              "visdrone2019", "uavdt", "uavtrack112")


def load_benchmark(name: str, root: str | Path, sequences: list[str] | None = None) -> list[BenchmarkSequence]:
    root = Path(root).expanduser()
    key = name.lower()
    if key in ("otb", "dtb70"):
        return otb_sequences(root, one_based=True, names=sequences)
    if key == "sot-train":
        return otb_sequences(root, one_based=False, names=sequences)
    if key in ("uav123", "uav123_10fps", "uav20l"):
        return uav123_sequences(root, {"uav123": "UAV123", "uav123_10fps": "UAV123_10fps", "uav20l": "UAV20L"}[key],
                                sequences)
    if key.startswith("visdrone"):
        return visdrone_sequences(root, sequences)
    if key == "uavdt":
        return uavdt_sequences(root, sequences)
    if key == "uavtrack112":
        return uavtrack112_sequences(root, sequences)
    raise DatasetLayoutError(f"unknown benchmark {name!r}; known: {', '.join(BENCHMARKS)}, synthetic")
