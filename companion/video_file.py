"""MP4 files a browser plays: H.264 video in yuv420p, written with PyAV.

OpenCV's own MP4 writer only offers MPEG-4 Part 2 (`mp4v`) on most installs, which browsers
refuse to play; PyAV's wheels bring FFmpeg with libx264, so the same file plays in a browser, in
Foxglove and in any desktop player without a system FFmpeg. The file is written with its index
first (`+faststart`), so a browser starts playing before it has the whole file.

yuv420p keeps colour at half resolution in both directions, so H.264 needs an even width and
height: an odd-sized frame is padded by one column or row at its right or bottom edge, a copy
of the edge pixels, never cropped (a box drawn on the last row stays in the video).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

from tracker.errors import StatrackError

log = logging.getLogger(__name__)

CODEC = "libx264"
PIXEL_FORMAT = "yuv420p"


class VideoError(StatrackError, RuntimeError):
    """A video that cannot be written; the message names the file."""


def even_size(width: int, height: int) -> tuple[int, int]:
    """The size a width x height frame is stored at: each side rounded up to even."""
    return width + width % 2, height + height % 2


class Mp4Writer:
    """BGR frames of one size (OpenCV's order, as drawn by cv2) in, an H.264 MP4 out.

    `quality` is x264's constant rate factor: 0 is lossless, 23 its default; 20 keeps the thin
    boxes and text of an overlay sharp at a few hundred kB a minute of 640x480."""

    def __init__(self, path: str | Path, width: int, height: int, fps: float, quality: int = 20) -> None:
        if width < 1 or height < 1:
            raise VideoError(f"{path}: a video needs frames of at least 1x1 pixels, got {width}x{height}")
        if not fps > 0:
            raise VideoError(f"{path}: the frame rate must be positive, got {fps}")
        self.path = Path(path)
        self.frame_size = (width, height)
        self.size = even_size(width, height)
        self.frames = 0
        try:
            self.path.open("wb").close()  # FFmpeg opens the file only at the first frame: fail here, not there
            self._container = av.open(str(self.path), "w", format="mp4", options={"movflags": "+faststart"})
        except (av.FFmpegError, OSError) as exc:
            raise VideoError(f"cannot write a video to {self.path}: {exc}") from None
        try:
            self._stream = self._container.add_stream(CODEC, rate=Fraction(fps).limit_denominator(1001))
            self._stream.width, self._stream.height = self.size
            self._stream.pix_fmt = PIXEL_FORMAT
            self._stream.options = {"crf": str(quality), "preset": "veryfast"}
        except (av.FFmpegError, ValueError) as exc:
            self._container.close()
            raise VideoError(f"{self.path}: this PyAV cannot encode H.264 ({exc})") from None

    def write(self, bgr: np.ndarray) -> None:
        """Append one [H, W, 3] uint8 BGR frame of the writer's size."""
        width, height = self.frame_size
        if bgr.shape != (height, width, 3) or bgr.dtype != np.uint8:
            raise VideoError(f"{self.path}: frame of shape {bgr.shape} {bgr.dtype}, expected ({height}, {width}, 3) "
                             "uint8")
        pad_w, pad_h = self.size[0] - width, self.size[1] - height
        if pad_w or pad_h:
            bgr = cv2.copyMakeBorder(bgr, 0, pad_h, 0, pad_w, cv2.BORDER_REPLICATE)
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(bgr), format="bgr24")
        self._mux(self._stream.encode(frame))
        self.frames += 1

    def close(self) -> int:
        """Flush the encoder and finish the file; the number of frames written."""
        container, self._container = self._container, None
        if container is not None:
            try:
                container.mux(self._stream.encode())
                container.close()
            except (av.FFmpegError, OSError) as exc:
                with contextlib.suppress(av.FFmpegError, OSError):
                    container.close()  # the first error is the one to report
                raise VideoError(f"cannot finish {self.path}: {exc}") from None
        return self.frames

    def _mux(self, packets) -> None:
        try:
            self._container.mux(packets)
        except (av.FFmpegError, OSError) as exc:
            raise VideoError(f"cannot write to {self.path}: {exc}") from None

    def __enter__(self) -> "Mp4Writer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_mp4(path: str | Path, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write BGR frames, all of the first one's size, to an H.264 MP4; the number written. No
    frame at all is an error: an empty file would only look like a video."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer: Mp4Writer | None = None
    try:
        for bgr in frames:
            if writer is None:
                writer = Mp4Writer(path, bgr.shape[1], bgr.shape[0], fps)
            writer.write(bgr)
    except BaseException:
        if writer is not None:
            with contextlib.suppress(VideoError):
                writer.close()  # the error that stopped the frames is the one to report
        raise
    written = writer.close() if writer is not None else 0
    if written == 0:
        raise VideoError(f"no frames to write to {path}")
    log.info("video: %s (%d frames %dx%d at %.1f fps, H.264)", path, written, *writer.size, fps)
    return written
