"""The overlay video of a replayed flight: each stored frame with the tracker box (green; grey
where the tracker kept its box without finding the target), the filter's box (yellow), the true
box when the simulator recorded one (blue), and the state and setpoint in text. Written with
OpenCV's VideoWriter (mp4v), so any player opens it."""

from __future__ import annotations

import bisect
import logging
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from .recording import RecordingError
from .recording_reader import Recording
from .replay import ReplayResult

log = logging.getLogger(__name__)

# BGR
GREEN, YELLOW, BLUE, WHITE, GREY = (40, 230, 60), (0, 215, 255), (255, 120, 40), (255, 255, 255), (150, 150, 150)


def _rect(image: np.ndarray, box, colour, thickness: int = 2) -> None:
    if box is None:
        return
    x, y, w, h = (int(round(v)) for v in box)
    cv2.rectangle(image, (x, y), (x + w, y + h), colour, thickness)


def _text(image: np.ndarray, lines: list[str]) -> None:
    for k, line in enumerate(lines):
        org = (8, 20 + 18 * k)
        cv2.putText(image, line, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, line, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, WHITE, 1, cv2.LINE_AA)


def write_overlay_video(recording: Recording, result: ReplayResult, path: str | Path, fps: float | None = None,
                        progress: bool = True) -> dict:
    """Returns {"path", "frames"}; raises RecordingError when nothing can be drawn or written."""
    rows = [r for r in result.frames if r.frame_index in recording.images]
    if not rows:
        raise RecordingError(f"{recording.path} stores no camera frames: no overlay video can be made")
    if fps is None:
        span = rows[-1].t - rows[0].t
        fps = float(np.clip((len(rows) - 1) / span, 1.0, 60.0)) if span > 0 else 10.0
    first = recording.image(rows[0].frame_index)
    height, width = first.shape[:2]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    if not writer.isOpened():
        raise RecordingError(f"OpenCV cannot write a video to {path} (mp4v)")
    tick_times = [t.t for t in result.ticks]
    written = 0
    try:
        for row in tqdm(rows, desc="video", unit="frame", disable=not progress, dynamic_ncols=True):
            rgb = recording.image(row.frame_index)
            if rgb is None or rgb.shape[:2] != (height, width):
                continue
            image = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
            _rect(image, row.truth_box, BLUE, 1)
            _rect(image, row.filter_box, YELLOW, 1)
            _rect(image, row.box, GREEN if row.found else GREY, 2)
            lines = [f"t {row.t - rows[0].t:6.2f} s  frame {row.frame_index}  score {row.score:.2f}"
                     + ("" if row.found else "  not found")]
            k = bisect.bisect_right(tick_times, row.t) - 1
            if k >= 0:
                tick = result.ticks[k]
                n, e, d = tick.position_ned
                lines.append(f"vehicle N {n:6.1f} E {e:6.1f} alt {-d:5.1f} m  {tick.action}")
                sp = tick.setpoint
                lines.append("setpoint none" if sp is None else
                             f"setpoint vN {sp[0]:5.2f} vE {sp[1]:5.2f} vD {sp[2]:5.2f} yaw {np.degrees(sp[3]):5.1f} deg/s")
            _text(image, lines)
            writer.write(image)
            written += 1
    finally:
        writer.release()
    if written == 0 or not path.is_file() or path.stat().st_size == 0:
        raise RecordingError(f"no frames could be written to {path}")
    log.info("overlay video: %s (%d frames at %.1f fps)", path, written, fps)
    return {"path": str(path), "frames": written, "fps": fps}
