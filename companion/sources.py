"""Frame sources behind one protocol. Each frame is stamped with its capture time (monotonic
seconds), and `read()` returns the newest frame only, never a growing queue: a slow tracker
skips frames instead of falling behind.

- `VideoSource`: OpenCV VideoCapture (device index, file, RTSP/HTTP URL, GStreamer pipeline);
  a grabber thread keeps the newest frame; a failing source is reopened with back-off. A file is
  played at its frame rate (the container's, or the one given) and then ends.
- `FolderSource`: an image folder, in name order, played at a frame rate on the mission's
  clock, and then ends.
- `SimulatedCamera`: the sim_bridge camera, reached only through its FrameSource boundary.

A source that can end (a file, a folder) says so with `ended`: the mission ends its follow then,
with its configured end action, instead of mistaking the silence for a lost target.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from tracker.errors import StatrackError
from tracker.frame_folders import DatasetLayoutError, frame_folder, image_files, read_rgb

log = logging.getLogger(__name__)


DEFAULT_FILE_FPS = 30.0  # a video file or folder whose frame rate is not known


class SourceError(StatrackError, RuntimeError):
    """A camera, file or folder that cannot deliver frames (missing, empty, unreadable)."""


@dataclass
class Frame:
    image: np.ndarray  # [H, W, 3] uint8 RGB
    capture_time: float  # time.monotonic() at capture
    index: int
    truth: Any = None  # simulator ground truth, when there is one
    sim_time: float | None = None  # the autopilot's clock at capture (simulated sources)


class FrameSource(Protocol):
    def read(self) -> Frame | None:
        """The newest frame not returned before, or None if there is none (yet)."""

    def close(self) -> None: ...


def source_ended(source: object) -> bool:
    """True once a source that can end (a file, a folder) has delivered its last frame."""
    return bool(getattr(source, "ended", False))


class VideoSource:
    """OpenCV VideoCapture with a grabber thread, newest-frame semantics and reopen back-off."""

    def __init__(self, spec: str | int, backoff_s: tuple[float, float] = (0.5, 8.0), loop_files: bool = False,
                 fps: float | None = None) -> None:
        self.spec = int(spec) if isinstance(spec, str) and spec.isdigit() else spec
        self.backoff = backoff_s
        self.loop_files = loop_files
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise SourceError(f"the source frame rate must be a positive number, got {fps!r}")
        self.fps = fps  # a file's playback rate (None: the container's, else DEFAULT_FILE_FPS)
        self._lock = threading.Lock()
        self._latest: Frame | None = None
        self._returned = -1
        self._count = 0
        self._stop = threading.Event()
        self.failures = 0
        self.ended = False
        self._thread = threading.Thread(target=self._run, name="video-source", daemon=True)
        self._thread.start()

    def _open(self) -> cv2.VideoCapture | None:
        cap = cv2.VideoCapture(self.spec)
        if not cap.isOpened():
            cap.release()
            return None
        return cap

    def _run(self) -> None:
        delay = self.backoff[0]
        cap = None
        is_file = isinstance(self.spec, str) and Path(self.spec).is_file()
        while not self._stop.is_set():
            if cap is None:
                cap = self._open()
                if cap is None:
                    self.failures += 1
                    log.warning("cannot open video source %r; retrying in %.1f s", self.spec, delay)
                    self._stop.wait(delay)
                    delay = min(delay * 2, self.backoff[1])
                    continue
                delay = self.backoff[0]
                if is_file:
                    period = 1.0 / self._file_fps(cap)
                    next_due = time.monotonic()
            ok, bgr = cap.read()
            stamp = time.monotonic()
            if not ok or bgr is None or bgr.ndim != 3:
                cap.release()
                cap = None
                if is_file and not self.loop_files:
                    self.ended = True
                    return
                self.failures += 1
                log.warning("video source %r stopped delivering; reopening", self.spec)
                continue
            with self._lock:
                self._latest = Frame(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), stamp, self._count)
                self._count += 1
            if is_file:  # played at its frame rate, as the camera that recorded it delivered it
                next_due += period
                self._stop.wait(max(0.0, next_due - time.monotonic()))
        if cap is not None:
            cap.release()

    def _file_fps(self, cap: cv2.VideoCapture) -> float:
        if self.fps is not None:
            return self.fps
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        return fps if math.isfinite(fps) and 0 < fps <= 1000 else DEFAULT_FILE_FPS

    def read(self) -> Frame | None:
        with self._lock:
            frame = self._latest
        if frame is None or frame.index == self._returned:
            return None
        self._returned = frame.index
        return frame

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


class FolderSource:
    """The images of a folder (or of its img/ subfolder, OTB layout) in name order, played at
    `fps` on `clock` (the mission's; the wall clock if None): `read()` returns the newest frame
    due, skipping those a slow tracker had no time for, as a live camera would, and `ended` turns
    True once the last frame's time has passed."""

    def __init__(self, folder: str | Path, fps: float | None = None, clock: Any = None) -> None:
        root = frame_folder(folder)
        if not root.is_dir():
            raise SourceError(f"image folder not found: {root}")
        try:
            self.files = image_files(root)
        except DatasetLayoutError as exc:
            raise SourceError(str(exc)) from None
        if not self.files:
            raise SourceError(f"image folder {root} holds no images")
        self.fps = DEFAULT_FILE_FPS if fps is None else float(fps)
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise SourceError(f"the source frame rate must be a positive number, got {fps!r}")
        self.clock = clock
        self._start: float | None = None
        self._returned = -1
        self.ended = False

    def _now(self) -> float:
        return self.clock.now() if self.clock is not None else time.monotonic()

    def read(self) -> Frame | None:
        now = self._now()
        if self._start is None:
            self._start = now  # the first frame is captured at the first read
        due = min(int((now - self._start) * self.fps + 1e-9), len(self.files))
        if due <= self._returned:
            return None
        if due >= len(self.files):
            self.ended = True  # the last frame's time has passed
            if self._returned >= len(self.files) - 1:
                return None
            due = len(self.files) - 1
        while due > self._returned:
            index, self._returned = due, due
            try:
                image = read_rgb(self.files[index])
            except DatasetLayoutError:
                log.warning("skipping unreadable image %s", self.files[index])
                due -= 1  # the newest readable one not returned yet
                continue
            return Frame(image, self._start + index / self.fps, index)
        return None

    def close(self) -> None:
        pass


class SimulatedCamera:
    """Frames rendered by sim_bridge from the vehicle's reported pose (its FrameSource boundary).

    On the wall clock `read()` returns a frame when one is due at `fps`, else None. On a
    lockstep clock the camera runs on a fixed grid of simulated time (every 1/fps s): `read()`
    waits for the next grid instant and renders the frame captured then, as a camera driver that
    hands over the newest frame would."""

    def __init__(self, bridge: Any, fps: float = 20.0, clock: Any = None) -> None:
        self.bridge = bridge
        self.period = 1.0 / fps
        self.clock = clock
        self._period_ms = max(1, int(round(1000.0 / fps)))
        self._last = -float("inf")
        self._index = 0
        self.broken = False  # set by tests and fault injection: the camera delivers nothing

    def read(self) -> Frame | None:
        if self.clock is not None and self.clock.simulated:
            now_ms = int(round(self.clock.now() * 1000.0))
            due_ms = -(-now_ms // self._period_ms) * self._period_ms  # the next grid instant
            if self._last > -math.inf and due_ms <= int(round(self._last * 1000.0)):
                due_ms += self._period_ms
            self.clock.sleep_until(due_ms / 1000.0)
            now = self._last = due_ms / 1000.0  # this instant is used, with or without a frame
        else:
            now = time.monotonic()
            if now - self._last < self.period:
                return None
        if self.broken:
            return None
        captured = self.bridge.read()
        if captured is None:
            return None
        self._last = now
        frame = Frame(captured.image, captured.capture_time, self._index, captured.truth, captured.sim_time)
        frame.pose = captured.pose  # type: ignore[attr-defined]  # the pose the frame was rendered from
        self._index += 1
        return frame

    def close(self) -> None:
        self.bridge.close()
