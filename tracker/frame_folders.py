"""Folders of frames and their ground truth as tracking benchmarks store them: image files read
in name order, and the OTB layout, `<root>/<seq>/img/*` beside `<root>/<seq>/groundtruth_rect.txt`
(x,y,w,h rows; commas, tabs or spaces).

It lives in tracker/ because training/ (dataset and benchmark readers) and companion/ (image
folder sources, `statrack energy --frames`) read the same folders, and companion/ may not import
training/. Only numpy and OpenCV are imported, so light users do not pay for torch.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .errors import StatrackError

# Every image type a frame folder may hold; names are matched without regard to case.
IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp"})
OTB_FRAMES = "img"
OTB_GROUND_TRUTH = "groundtruth_rect.txt"


class DatasetLayoutError(StatrackError, RuntimeError):
    """The files on disk do not have the layout this reader expects; the message names the path."""


def require_dir(path: Path, what: str) -> Path:
    """`path` if it is a folder; otherwise a DatasetLayoutError that says what was expected there."""
    if not path.is_dir():
        raise DatasetLayoutError(f"{what}: expected a folder at {path}")
    return path


def image_files(folder: Path, what: str = "frame folder") -> list[Path]:
    """The images of `folder` in name order (frame i is the i-th). A missing folder or one with no
    image in it is an error: a sequence without frames is a wrong path, not an empty sequence."""
    require_dir(folder, what)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise DatasetLayoutError(f"no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in {folder}")
    return files


def frame_folder(folder: str | Path) -> Path:
    """The folder whose images are the frames: `folder` itself, or its img/ subfolder when it has
    one, so a user may name an OTB sequence or its frame folder alike."""
    root = Path(folder)
    return root / OTB_FRAMES if (root / OTB_FRAMES).is_dir() else root


def read_rgb(path: Path) -> np.ndarray:
    """[H, W, 3] uint8 RGB, the tracker's frame convention (OpenCV decodes to BGR)."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DatasetLayoutError(f"cannot read image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_boxes(path: Path) -> np.ndarray:
    """[N, 4] x,y,w,h rows as written (no shift of origin), separated by commas, tabs or spaces;
    'NaN' entries become NaN. A malformed row is an error naming its line: a silently skipped row
    would pair every later box with the wrong frame."""
    if not path.is_file():
        raise DatasetLayoutError(f"annotation file missing: {path}")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace("\t", " ").split()
        if len(parts) != 4:
            raise DatasetLayoutError(f"{path}:{number}: expected 4 numbers (x,y,w,h), got {line!r}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise DatasetLayoutError(f"{path}:{number}: not numbers: {line!r}") from None
    if not rows:
        raise DatasetLayoutError(f"annotation file is empty: {path}")
    return np.asarray(rows, dtype=np.float64)


def otb_sequence_names(root: Path) -> list[str]:
    """The sequences of an OTB-layout root in name order: its subfolders with a ground-truth file."""
    require_dir(root, "OTB-layout root")
    names = sorted(p.name for p in root.iterdir() if p.is_dir() and (p / OTB_GROUND_TRUTH).is_file())
    if not names:
        raise DatasetLayoutError(f"no <seq>/{OTB_GROUND_TRUTH} folders under {root}")
    return names


def otb_frames(root: Path, name: str) -> list[Path]:
    """The frame files of sequence `name` under an OTB-layout root."""
    return image_files(root / name / OTB_FRAMES, "OTB-layout frame folder")


def otb_boxes(root: Path, name: str) -> np.ndarray:
    """The ground truth of sequence `name` under an OTB-layout root, as written in the file."""
    return read_boxes(root / name / OTB_GROUND_TRUTH)


def ground_truth_beside(folder: str | Path) -> Path | None:
    """The OTB ground-truth file of a sequence named by its folder or by its img/ folder, if any."""
    root = Path(folder)
    return next((p for p in (root / OTB_GROUND_TRUTH, root.parent / OTB_GROUND_TRUTH) if p.is_file()), None)
