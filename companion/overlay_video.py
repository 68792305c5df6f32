"""The overlay video of a replayed flight: each stored frame with the tracker box (green; grey
where the tracker kept its box without finding the target), the filter's box (yellow), the true
box when the simulator recorded one (blue), and the state and setpoint in text. Written as H.264
MP4 (companion.video_file), so a browser plays it. `statrack demo` draws its clip with the same
helpers and writer. The frames are read in one pass as they are drawn, so a recording read
lazily (`companion.recording_stream`) never holds more than the frame being drawn."""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from .recording import RecordingError
from .replay import AnyRecording, FrameRow, ReplayResult
from .video_file import write_mp4


# BGR
GREEN, YELLOW, BLUE, WHITE, GREY = (40, 230, 60), (0, 215, 255), (255, 120, 40), (255, 255, 255), (150, 150, 150)


def draw_box(image: np.ndarray, box, colour, thickness: int = 2) -> None:
    """An (x, y, w, h) box on a BGR image, in place; nothing for None."""
    if box is None:
        return
    x, y, w, h = (int(round(v)) for v in box)
    cv2.rectangle(image, (x, y), (x + w, y + h), colour, thickness)


def draw_text(image: np.ndarray, lines: list[str], colours: list | None = None) -> None:
    """Lines of text from the top-left corner, outlined in black so they read on any background."""
    for k, line in enumerate(lines):
        org = (8, 20 + 18 * k)
        colour = colours[k] if colours else WHITE
        cv2.putText(image, line, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, line, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)


def write_overlay_video(recording: AnyRecording, result: ReplayResult, path: str | Path, fps: float | None = None,
                        progress: bool = True) -> dict:
    """Returns {"path", "frames", "fps"}; raises RecordingError when nothing can be drawn, and
    video_file.VideoError when nothing can be written. `result` must hold its rows (a replay with
    keep_rows)."""
    rows = [r for r in result.frames if r.has_image]
    if not rows:
        raise RecordingError(f"{recording.path} stores no camera frames: no overlay video can be made")
    if fps is None:
        span = rows[-1].t - rows[0].t
        fps = float(np.clip((len(rows) - 1) / span, 1.0, 60.0)) if span > 0 else 10.0
    t0 = rows[0].t
    images = recording.images_for([r.frame_index for r in rows])
    rows = tqdm(rows, desc="video", unit="frame", disable=not progress, dynamic_ncols=True)
    written = write_mp4(path, _overlay_frames(images, result, rows, t0), fps)
    return {"path": str(path), "frames": written, "fps": fps}


def _overlay_frames(images: Iterator[np.ndarray | None], result: ReplayResult, rows: Iterable[FrameRow],
                    t0: float) -> Iterator[np.ndarray]:
    """The replayed frames with their boxes and text (times from t0), as BGR images of the first
    frame's size (a stored frame of another size, or one that cannot be decoded, is left out).
    `images` gives each row's stored frame (RGB, None if not stored), in the rows' order."""
    size = None
    tick_times = [t.t for t in result.ticks]
    for row, rgb in zip(rows, images):
        if rgb is None or (size is not None and rgb.shape[:2] != size):
            continue
        size = rgb.shape[:2]
        image = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
        draw_box(image, row.truth_box, BLUE, 1)
        draw_box(image, row.filter_box, YELLOW, 1)
        draw_box(image, row.box, GREEN if row.found else GREY, 2)
        lines = [f"t {row.t - t0:6.2f} s  frame {row.frame_index}  score {row.score:.2f}"
                 + ("" if row.found else "  not found")]
        k = bisect.bisect_right(tick_times, row.t) - 1
        if k >= 0:
            tick = result.ticks[k]
            n, e, d = tick.position_ned
            lines.append(f"vehicle N {n:6.1f} E {e:6.1f} alt {-d:5.1f} m  {tick.action}")
            sp = tick.setpoint
            lines.append("setpoint none" if sp is None else
                         f"setpoint vN {sp[0]:5.2f} vE {sp[1]:5.2f} vD {sp[2]:5.2f} yaw {np.degrees(sp[3]):5.1f} deg/s")
        draw_text(image, lines)
        yield image
