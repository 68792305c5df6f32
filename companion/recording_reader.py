"""Reading a flight recording back whole, up to its last complete chunk.

`read_recording` keeps every message in memory (`Recording`): what tests and short flights want
when they look things up by frame or topic. It costs the whole file and more (about 74 MB
resident per recorded minute of JPEG frames); `statrack replay` reads lazily instead
(`companion.recording_stream.open_recording`), and both read through the same passes, so a
recording cut short by a crash or a full disk reads the same either way: everything before the
first incomplete or damaged record, with `truncated` saying where and why it stopped. Files that
are not MCAP, or MCAP files that are not statrack recordings, raise `RecordingError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from . import topics
from .recording import RecordingError
from .recording_stream import ReplayStep, RecordingStream, check_config, check_seq, decode_image

__all__ = ["Recording", "RecordingError", "read_recording"]


@dataclass
class Recording:
    path: Path
    config: dict
    events: list[dict]  # pipeline inputs/outputs in the order applied, each with "topic" and "seq"
    images: dict[int, tuple[str, bytes]] = field(default_factory=dict)  # frame index -> (format, bytes)
    truth: dict[int, dict] = field(default_factory=dict)  # frame index -> truth
    safety: list[dict] = field(default_factory=list)  # {"t", "kind", "detail"}, t in run seconds
    mavlink: list[dict] = field(default_factory=list)  # {"direction", "unix_time", "type", "data"}
    summary: dict | None = None
    truncated: str | None = None  # why reading stopped before the end, None for a complete file
    bytes_read: int = 0

    @property
    def complete(self) -> bool:
        return self.truncated is None and self.summary is not None

    @property
    def stores_images(self) -> bool:
        return bool(self.images)

    def image(self, index: int) -> np.ndarray | None:
        """The frame as RGB, or None when it was not stored (subsampled, dropped, or no images)."""
        return decode_image(self.images.get(index), self.path, index)

    def of(self, topic: str) -> list[dict]:
        return [e for e in self.events if e["topic"] == topic]

    def run_time(self, unix_ns: int) -> float:
        """Log time (wall clock, ns) to the run's monotonic seconds."""
        return self.config["monotonic"] + (unix_ns - self.config["wall_time_ns"]) * 1e-9

    # -- what a replay reads, as `RecordingStream` gives it --------------------------------------
    def steps(self) -> Iterator[ReplayStep]:
        for event in self.events:
            index = event.get("frame_index")
            if index is None:
                yield ReplayStep(event, None, None)
            else:
                yield ReplayStep(event, self.truth.get(int(index)), self.images.get(int(index)))

    def images_for(self, indices: Iterable[int]) -> Iterator[np.ndarray | None]:
        return (self.image(index) for index in indices)

    def truth_path(self) -> np.ndarray:
        """[N, 2] north and east of the true target, one row per recorded frame, in time order."""
        truth = [t for t in sorted(self.truth.values(), key=lambda t: t["capture_time"]) if t.get("target_ned")]
        return np.array([t["target_ned"][:2] for t in truth], dtype=float).reshape(-1, 2)


def read_recording(path: str | Path) -> Recording:
    stream = RecordingStream(path)  # the file, its magic, its profile and its run config are checked here
    out = Recording(stream.path, stream.config, [])
    for topic, _, value in stream.messages():
        if topic == topics.CONFIG:
            out.config = value
        elif topic in topics.PIPELINE:
            out.events.append(value)
        elif topic == topics.IMAGE:
            index, stored = value
            out.images[len(out.images) if index is None else index] = stored
        elif topic == topics.TRUTH:
            out.truth[int(value["frame_index"])] = value
        elif topic in (topics.MAVLINK_IN, topics.MAVLINK_OUT):
            out.mavlink.append(value)
        elif topic == topics.SUMMARY:
            out.summary = value
    check_config(out.path, out.config)
    for event in out.events:
        check_seq(out.path, event)
    out.events.sort(key=lambda e: e["seq"])
    out.truncated, out.safety, out.bytes_read = stream.truncated, stream.safety, stream.bytes_read
    return out
