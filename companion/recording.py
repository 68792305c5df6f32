"""Flight recording: one MCAP file per run, readable by Foxglove and by `statrack replay`.

Camera frames, image annotations and safety events use the Foxglove protobuf schemas
(`foxglove.CompressedImage`, `foxglove.ImageAnnotations`, `foxglove.Log`), so Foxglove shows
the video with the boxes drawn and the events in its log panel. Everything else (the run's
config, tracker results, pipeline inputs and outputs, vehicle state, simulator truth, raw
MAVLink bytes) is JSON with a JSON schema, which Foxglove plots and tables read as they are.

Crash safety: a writer thread owns the file and closes a chunk at least every `flush_s`
seconds (`mcap.Writer.flush`), so a run killed at any moment leaves a file readable up to its
last complete chunk. The control loop never waits on the disk: it only enqueues; images are
encoded in the writer thread and dropped (counted) if the disk falls behind, pipeline records
never are.
"""

from __future__ import annotations

import base64
import json
import logging
import queue
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from tracker.errors import StatrackError

from .topics import (ACTIVATE, ANNOTATIONS, CONFIG, IMAGE, INIT, MAVLINK_IN, MAVLINK_OUT, MEASUREMENT, SAFETY, SUMMARY,
                     TICK, TRUTH)

log = logging.getLogger(__name__)

PROFILE = "statrack"
FORMAT_VERSION = 1

_JSON_TOPICS = {
    CONFIG: "statrack.RunConfig",
    TRUTH: "statrack.Truth",
    MAVLINK_IN: "statrack.MavlinkBytes",
    MAVLINK_OUT: "statrack.MavlinkBytes",
    SUMMARY: "statrack.RunSummary",
    INIT: "statrack.TrackerInit",
    ACTIVATE: "statrack.FollowActivate",
    MEASUREMENT: "statrack.Measurement",
    TICK: "statrack.SetpointTick",
}
_PROTO_TOPICS = {IMAGE: CompressedImage, ANNOTATIONS: ImageAnnotations, SAFETY: Log}

_COLOURS = {"tracker": Color(r=0.1, g=0.9, b=0.2, a=1.0), "filter": Color(r=1.0, g=0.85, b=0.0, a=1.0),
            "truth": Color(r=0.2, g=0.5, b=1.0, a=1.0)}


class RecordingError(StatrackError, RuntimeError):
    """A recording that cannot be written or read; the message names the file and the problem."""


# on a simulated clock, how long (wall seconds) a frame waits for the backlog before it is dropped
# after all: a writer stuck on a dead disk must not hold the flight for ever
ROOM_WAIT_S = 10.0


@dataclass(frozen=True)
class RecordingConfig:
    """How a run is recorded. image_format png is lossless: a replay that reruns the tracker then
    sees exactly the frames the flight saw; jpeg (the default) is ~10x smaller."""

    image_format: str = "jpeg"  # jpeg | png | none
    jpeg_quality: int = 90
    image_fps: float | None = None  # store at most this many frames per second (None: every processed frame)
    chunk_bytes: int = 1 << 20
    flush_s: float = 1.0  # a kill loses at most this much
    max_pending_images: int = 40

    def __post_init__(self) -> None:
        if self.image_format not in ("jpeg", "png", "none"):
            raise RecordingError(f"image format must be jpeg, png or none, got {self.image_format!r}")
        if not 1 <= self.jpeg_quality <= 100:
            raise RecordingError(f"jpeg quality must be 1..100, got {self.jpeg_quality}")
        if self.image_fps is not None and self.image_fps <= 0:
            raise RecordingError(f"image fps must be positive, got {self.image_fps}")


_ANNOTATIONS_HAVE_TIMESTAMP = "timestamp" in ImageAnnotations.DESCRIPTOR.fields_by_name


def _json_schema(name: str) -> bytes:
    return json.dumps({"title": name, "type": "object"}).encode()


def _stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _box_points(box) -> list[Point2]:
    x, y, w, h = (float(v) for v in box)
    return [Point2(x=x, y=y), Point2(x=x + w, y=y), Point2(x=x + w, y=y + h), Point2(x=x, y=y + h)]


def encode_image(image_rgb: np.ndarray, fmt: str, quality: int) -> bytes:
    bgr = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if fmt == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", bgr, params)
    if not ok:
        raise RecordingError(f"OpenCV could not encode a frame as {fmt}")
    return buf.tobytes()


def _plain(value: Any) -> Any:
    """JSON-ready copy: numpy scalars and arrays to Python numbers and lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


class Recorder:
    """Writes one run to `path`. All methods are thread-safe and never block on the disk on the
    wall clock (images beyond the backlog are dropped and counted). On a simulated clock
    (lockstep) a frame waits for room in the backlog instead: no wall time the waiting costs can
    reach the flight there, and the recording keeps every frame."""

    def __init__(self, path: str | Path, run_config: dict, cfg: RecordingConfig | None = None,
                 clock=None) -> None:
        self.path = Path(path)
        self._now = clock.now if clock is not None else time.monotonic  # the run's clock (simulated in lockstep)
        self._wait_for_room = bool(getattr(clock, "simulated", False))
        self.cfg = cfg or RecordingConfig()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(f"cannot create recording {self.path}: {exc}") from None
        self._writer = Writer(self._file, chunk_size=self.cfg.chunk_bytes, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"statrack-recorder/{FORMAT_VERSION}")
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        for topic, schema in _JSON_TOPICS.items():
            sid = self._writer.register_schema(schema, "jsonschema", _json_schema(schema))
            self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        for topic, message_class in _PROTO_TOPICS.items():
            sid = self._writer.register_schema(message_class.DESCRIPTOR.full_name, "protobuf",
                                               build_file_descriptor_set(message_class).SerializeToString())
            self._channels[topic] = self._writer.register_channel(topic, "protobuf", sid)
        # run time (the companion's clock) -> wall-clock log time (what Foxglove's timeline shows)
        self._mono0, self._wall0 = self._now(), time.time_ns()
        self._queue: queue.Queue = queue.Queue()
        self._pending_images = 0
        self._last_image_t: float | None = None
        self.images_written = 0
        self.images_dropped = 0
        self.messages_written = 0
        self._lock = threading.Lock()
        self._room = threading.Condition(self._lock)  # the writer took an image off the backlog
        self._closed = False
        self._error: str | None = None
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        self.event(CONFIG, self._mono0, {"format_version": FORMAT_VERSION, "wall_time_ns": self._wall0,
                                         "monotonic": self._mono0, "recording": asdict(self.cfg), **run_config})

    # -- producers (any thread) ----------------------------------------------------------------
    def log_time_ns(self, t: float) -> int:
        return self._wall0 + int(round((t - self._mono0) * 1e9))

    def event(self, topic: str, t: float, payload: dict) -> None:
        if topic not in _JSON_TOPICS:
            raise RecordingError(f"unknown recording topic {topic}")
        self._put(("json", topic, t, _plain(payload)))

    def frame(self, index: int, t: float, image_rgb: np.ndarray, force: bool = False) -> None:
        """`force`: store it whatever the rate limit and backlog (frames a tracker was initialised on)."""
        if self.cfg.image_format == "none":
            return
        with self._room:
            if not force and self.cfg.image_fps is not None and self._last_image_t is not None \
                    and t - self._last_image_t < 1.0 / self.cfg.image_fps - 1e-6:
                return
            if not force and self._pending_images >= self.cfg.max_pending_images and not (
                    self._wait_for_room and self._room.wait_for(self._has_room, timeout=ROOM_WAIT_S)):
                self.images_dropped += 1
                return
            self._pending_images += 1
            self._last_image_t = t
        self._put(("image", IMAGE, t, (index, image_rgb)))

    def _has_room(self) -> bool:
        # a writer that has stopped (an error, closing) takes nothing more: do not wait for it
        return self._pending_images < self.cfg.max_pending_images or self._error is not None or self._closed

    def truth(self, index: int, t: float, truth: Any) -> None:
        self._put(("json", TRUTH, t, {"frame_index": index, "capture_time": t,
                                      "box": _plain(truth.box), "visibility": float(truth.visibility),
                                      "in_view": bool(truth.in_view), "target_ned": _plain(truth.target_ned),
                                      "target_velocity_ned": _plain(getattr(truth, "target_velocity_ned", None)),
                                      "distractor_boxes": _plain(getattr(truth, "distractor_boxes", []))}))

    def annotations(self, t: float, tracker_box, filter_box, truth_box) -> None:
        self._put(("annotations", ANNOTATIONS, t, (tracker_box, filter_box, truth_box)))

    def safety_event(self, t: float, kind: str, detail: str) -> None:
        self._put(("log", SAFETY, t, (kind, detail)))

    def mavlink(self, direction: str, unix_time: float, data: bytes, msg_type: str) -> None:
        """Raw MAVLink bytes, `direction` in (in, out); `unix_time` in seconds (the link's clock)."""
        topic = MAVLINK_IN if direction == "in" else MAVLINK_OUT
        self._put(("json", topic, self._now(), {"unix_time": unix_time, "type": msg_type,
                                                      "data": base64.b64encode(bytes(data)).decode()}))

    def _put(self, item: tuple) -> None:
        if self._closed:
            return
        self._queue.put(item)

    # -- the writer thread -----------------------------------------------------------------------
    def _run(self) -> None:
        next_flush = time.monotonic() + self.cfg.flush_s
        while True:
            try:
                item = self._queue.get(timeout=0.1)
            except queue.Empty:
                item = None
            if item is not None and item[0] == "stop":
                break
            if item is not None and self._error is None:
                try:
                    self._write(*item)
                except Exception as exc:  # a full disk or a bad frame: stop writing, keep flying
                    self._error = f"{type(exc).__name__}: {exc}"
                    log.error("recording %s stopped: %s", self.path, self._error)
                    with self._room:  # a frame waiting for room waits no longer
                        self._room.notify_all()
            if time.monotonic() >= next_flush and self._error is None:
                next_flush = time.monotonic() + self.cfg.flush_s
                try:
                    self._writer.flush()
                except Exception as exc:
                    self._error = f"{type(exc).__name__}: {exc}"

    def _write(self, kind: str, topic: str, t: float, payload: Any) -> None:
        ns = self.log_time_ns(t)
        if kind == "json":
            data = json.dumps(payload, separators=(",", ":")).encode()
        elif kind == "image":
            index, image = payload
            with self._room:
                self._pending_images -= 1
                self._room.notify_all()
            fmt = self.cfg.image_format
            try:
                encoded = encode_image(image, fmt, self.cfg.jpeg_quality)
            except (RecordingError, cv2.error) as exc:  # one bad frame: drop it, keep recording
                self.images_dropped += 1
                log.warning("frame %d not recorded: %s", index, exc)
                return
            data = CompressedImage(timestamp=_stamp(ns), frame_id=f"camera:{index}", data=encoded,
                                   format=fmt).SerializeToString()
            self.images_written += 1
        elif kind == "annotations":
            points = [PointsAnnotation(timestamp=_stamp(ns), type=PointsAnnotation.Type.LINE_LOOP,
                                       points=_box_points(box), outline_color=_COLOURS[name], thickness=2.0)
                      for name, box in zip(("tracker", "filter", "truth"), payload) if box is not None]
            annotations = ImageAnnotations(points=points)  # each box carries its own timestamp too
            if _ANNOTATIONS_HAVE_TIMESTAMP:  # foxglove-schemas-protobuf 0.4 on; 0.3 has no such field
                annotations.timestamp.CopyFrom(_stamp(ns))
            data = annotations.SerializeToString()
        elif kind == "log":
            name, detail = payload
            data = Log(timestamp=_stamp(ns), level=Log.Level.WARNING, message=detail, name=name).SerializeToString()
        else:
            raise RecordingError(f"unknown record kind {kind}")
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self._writer.add_message(self._channels[topic], log_time=ns, data=data, publish_time=ns, sequence=seq)
        self.messages_written += 1

    def close(self, summary: dict | None = None) -> dict:
        """Finish the file (summary, index). Returns what was written; safe to call twice."""
        if self._closed:
            return self.stats()
        self.event(SUMMARY, self._now(), {"summary": summary or {}, "images_dropped": self.images_dropped})
        self._queue.put(("stop", "", 0.0, None))
        self._closed = True
        self._thread.join(timeout=60.0)
        if self._thread.is_alive():  # the disk is stuck: leave the file as its last complete chunk
            self._error = self._error or "the writer thread did not finish within 60 s"
        try:
            if self._error is None:
                self._writer.finish()
        except Exception as exc:
            self._error = f"{type(exc).__name__}: {exc}"
        finally:
            self._file.close()
        if self._error:
            log.error("recording %s is incomplete: %s", self.path, self._error)
        return self.stats()

    def stats(self) -> dict:
        size = self.path.stat().st_size if self.path.exists() else 0
        return {"path": str(self.path), "bytes": size, "images": self.images_written,
                "images_dropped": self.images_dropped, "messages": self.messages_written, "error": self._error}
