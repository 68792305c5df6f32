"""Pre-flight checks of `statrack fly --connect`: everything that can be checked on the ground is
checked before the vehicle is asked to do anything (arm, mode change, take-off).

Order: the autopilot URL parses (before anything loads), the camera opens and delivers a frame,
the box lies inside that frame, the tracker loads and runs on it, the autopilot answers. Any
failure is one line (a `CommandError`, exit status 2) and nothing that could move the vehicle
has been sent.
"""

from __future__ import annotations

import logging
import math
import threading
from pathlib import Path

import cv2
import numpy as np

from companion.sources import SourceError
from tracker.frame_folders import DatasetLayoutError, frame_folder, image_files, read_rgb

from .common import CommandError

log = logging.getLogger(__name__)

SIM_SOURCE = "sim:"  # --source sim:URL: the rendered world, from the autopilot's pose on a second link


def is_sim_source(spec: str | None) -> bool:
    return bool(spec) and spec.startswith(SIM_SOURCE)


def _is_stream(spec: str) -> bool:
    return spec.isdigit() or "://" in spec or "!" in spec  # a device index, a URL, a GStreamer pipeline


def check_source_spec(spec: str) -> None:
    """What can be told from the words alone: a file or folder that is not there."""
    if _is_stream(spec):
        return
    path = Path(spec)
    if not path.exists():
        raise CommandError(f"--source {spec}: no such video file or image folder")


def probe_frame(spec: str, timeout_s: float = 15.0) -> np.ndarray:
    """The source's first frame (RGB), read by a probe that is closed again, so the mission's own
    source starts playing when the mission needs it. A camera that delivers nothing within
    `timeout_s` (an unreachable RTSP URL can block OpenCV for longer) is an error."""
    check_source_spec(spec)
    path = Path(spec)
    if not _is_stream(spec) and path.is_dir():
        try:
            files = image_files(frame_folder(path))
        except DatasetLayoutError as exc:
            raise CommandError(f"--source {spec}: {exc}") from None
        if not files:
            raise CommandError(f"--source {spec}: the image folder holds no images")
        try:
            return read_rgb(files[0])
        except DatasetLayoutError as exc:
            raise CommandError(f"--source {spec}: {exc}") from None
    result: dict = {}

    def grab() -> None:
        cap = cv2.VideoCapture(int(spec) if spec.isdigit() else spec)
        try:
            if cap.isOpened():
                ok, bgr = cap.read()
                if ok and bgr is not None and bgr.ndim == 3:
                    result["image"] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        finally:
            cap.release()

    thread = threading.Thread(target=grab, name="camera-probe", daemon=True)
    thread.start()
    thread.join(timeout_s)
    if "image" not in result:
        what = "did not open or delivered no frame" if not thread.is_alive() else f"gave no frame within {timeout_s:.0f} s"
        raise CommandError(f"--source {spec}: the camera or video {what}")
    return result["image"]


def check_box(box: tuple[float, float, float, float], shape: tuple[int, ...]) -> None:
    """The initial box must have an area and lie inside the frame it is drawn on."""
    height, width = int(shape[0]), int(shape[1])
    x, y, w, h = box
    if not all(math.isfinite(v) for v in box) or w <= 0 or h <= 0:
        raise CommandError(f"--box {','.join(f'{v:g}' for v in box)}: needs a positive width and height")
    if x < 0 or y < 0 or x + w > width or y + h > height:
        raise CommandError(f"--box {','.join(f'{v:g}' for v in box)} does not lie inside the {width}x{height} "
                           "frame (x,y is the top-left corner, in pixels)")


def check_tracker(tracker, image: np.ndarray, box: tuple[float, float, float, float]) -> None:
    """The tracker initialises on the frame and answers the next one with a finite box."""
    try:
        tracker.init(image, box)
        result = tracker.update(image) if not hasattr(tracker, "update_frame") else None
    except (SourceError, ValueError, RuntimeError) as exc:
        raise CommandError(f"the tracker failed on the first frame: {type(exc).__name__}: {exc}") from None
    if result is not None and not all(math.isfinite(float(v)) for v in result.box):
        raise CommandError("the tracker's answer on the first frame is not finite")
    log.info("pre-flight: the tracker runs on the first frame (score %.2f)", result.score if result else 1.0)


def check_writable(path: Path, what: str) -> None:
    """Create `path`'s folder and prove that a file can be written there, before anything connects:
    a flight whose report or recording cannot be written loses what it measured, and learning that
    after the landing is too late."""
    import tempfile

    folder = path.parent
    if folder.exists() and not folder.is_dir():
        raise CommandError(f"the {what} cannot be written to {folder}: it is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".statrack-write-check-"):
            pass
    except OSError as exc:
        raise CommandError(f"the {what} cannot be written to {folder}: {exc.strerror or exc}") from None
    if path.is_dir():
        raise CommandError(f"the {what} path {path} is a folder: give a file name")
