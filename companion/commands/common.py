"""Helpers shared by subcommands: building trackers from CLI words, reading frame folders."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tracker.base import valid_boxes
from tracker.errors import StatrackError
from tracker.frame_folders import frame_folder, ground_truth_beside, image_files, read_boxes


class CommandError(StatrackError, RuntimeError):
    """A user-facing error: printed without a traceback, exit status 2."""


def build_tracker(spec: str, checkpoint: str | None = None, mode: str = "integer"):
    """'statrack' | 'statrack_s' | any named config | a model-config YAML | a checkpoint path | 'opencv-<kind>'."""
    from tracker.factory import create_tracker
    from tracker.runtime import RuntimeConfig

    return create_tracker(spec, checkpoint, RuntimeConfig(mode=mode))


def frame_files(folder: str | Path) -> list[Path]:
    """Sorted image files of a folder, or of its img/ subfolder (OTB layout)."""
    root = Path(folder)
    if not root.is_dir():
        raise CommandError(f"frame folder not found: {root}")
    return image_files(frame_folder(root))


def first_box(folder: str | Path) -> tuple[float, float, float, float] | None:
    """The first box with an area in the OTB ground truth beside the frames, if there is one:
    earlier rows mark frames without the target."""
    path = ground_truth_beside(folder)
    if path is None:
        return None
    boxes = read_boxes(path)
    valid = np.flatnonzero(valid_boxes(boxes))
    if not len(valid):
        return None
    x, y, w, h = (float(v) for v in boxes[valid[0]])
    return x, y, w, h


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
