"""Helpers shared by subcommands: building trackers from CLI words, reading frame folders."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tracker.errors import StatrackError

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp"}


class CommandError(StatrackError, RuntimeError):
    """A user-facing error: printed without a traceback, exit status 2."""


def build_tracker(spec: str, checkpoint: str | None = None, mode: str = "integer"):
    """'statrack' | 'statrack_s' | any named config | a model-config YAML | a checkpoint path | 'opencv-<kind>'."""
    from tracker.factory import create_tracker
    from tracker.runtime import RuntimeConfig

    return create_tracker(spec, checkpoint, RuntimeConfig(mode=mode))


def image_files(folder: str | Path) -> list[Path]:
    """Sorted image files of a folder, or of its img/ subfolder (OTB layout)."""
    root = Path(folder)
    if not root.is_dir():
        raise CommandError(f"frame folder not found: {root}")
    if (root / "img").is_dir():
        root = root / "img"
    files = sorted(p for p in root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise CommandError(f"no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in {root}")
    return files


def read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise CommandError(f"cannot decode image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def first_box(folder: str | Path) -> tuple[float, float, float, float] | None:
    """The first non-empty row of an OTB-style groundtruth_rect.txt beside the frames, if any."""
    root = Path(folder)
    for candidate in (root / "groundtruth_rect.txt", root.parent / "groundtruth_rect.txt"):
        if candidate.is_file():
            for line in candidate.read_text().splitlines():
                parts = [p for p in line.replace(",", " ").replace("\t", " ").split() if p]
                if len(parts) == 4:
                    box = tuple(float(p) for p in parts)
                    if box[2] > 0 and box[3] > 0:
                        return box  # type: ignore[return-value]
    return None


def parse_box(text: str) -> tuple[float, float, float, float]:
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        raise CommandError(f"--box must be x,y,w,h numbers, got {text!r}") from None
    if len(parts) != 4:
        raise CommandError(f"--box must be x,y,w,h, got {text!r}")
    return parts[0], parts[1], parts[2], parts[3]


def emit_json(data: Any, out: str | None, to_stdout: bool) -> None:
    text = json.dumps(data, indent=2, default=float)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text + "\n")
    if to_stdout:
        sys.stdout.write(text + "\n")


def parse_seeds(text: str) -> list[int]:
    """'A-B' (inclusive) or a comma list of integers."""
    try:
        if "-" in text:
            a, b = (int(v) for v in text.split("-", 1))
            return list(range(a, b + 1))
        return [int(v) for v in text.split(",") if v]
    except ValueError:
        raise CommandError(f"--seeds must be A-B or a comma list of integers, got {text!r}") from None


def benchmark_sequences(dataset: str, root: str | None, names_csv: str | None, seeds: str, frames: int) -> list:
    """The sequences `statrack eval` and `statrack probe` run on: generated ones (synthetic,
    rendered) by seed, or a benchmark folder's, optionally a comma-separated subset."""
    from training.datasets.benchmarks import load_benchmark, rendered_sequences, synthetic_sequences

    names = [s for s in (names_csv or "").split(",") if s] or None
    if dataset in ("synthetic", "rendered"):
        make = synthetic_sequences if dataset == "synthetic" else rendered_sequences
        sequences = make(parse_seeds(seeds), frames)
        if names:
            sequences = [s for s in sequences if s.name in names]
    else:
        if not root:
            raise CommandError(f"--root is required for {dataset}")
        sequences = load_benchmark(dataset, root, names)
    if not sequences:
        raise CommandError("no sequences to evaluate")
    return sequences
