"""Reading a flight recording back, whole or up to its last complete chunk.

The file is read sequentially (`mcap.stream_reader.StreamReader`, chunk CRCs checked), not
through its summary, so a recording cut short by a crash or a full disk is still readable:
everything before the first incomplete or damaged record is returned and `truncated` says
where and why it stopped. Files that are not MCAP, or MCAP files that are not statrack
recordings, raise `RecordingError` with the reason.
"""

from __future__ import annotations

import base64
import json
import logging
import struct
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import zstandard
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Header, Message, Schema
from mcap.stream_reader import StreamReader

from . import recording as rec
from . import topics
from .recording import RecordingError

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"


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

    def image(self, index: int) -> np.ndarray | None:
        """The frame as RGB, or None when it was not stored (subsampled, dropped, or no images)."""
        stored = self.images.get(index)
        if stored is None:
            return None
        bgr = cv2.imdecode(np.frombuffer(stored[1], np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise RecordingError(f"{self.path}: frame {index} is not a decodable {stored[0]} image")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def of(self, topic: str) -> list[dict]:
        return [e for e in self.events if e["topic"] == topic]

    def run_time(self, unix_ns: int) -> float:
        """Log time (wall clock, ns) to the run's monotonic seconds."""
        return self.config["monotonic"] + (unix_ns - self.config["wall_time_ns"]) * 1e-9


def _check_magic(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc}") from None
    if head != MAGIC:
        raise RecordingError(f"{path} is not an MCAP file (it does not start with the MCAP magic bytes)")


def read_recording(path: str | Path) -> Recording:
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"recording not found: {path}")
    _check_magic(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    config: dict | None = None
    events: list[dict] = []
    out = Recording(path, {}, events)
    truncated = None
    pending_safety: list[tuple[int, str, str]] = []
    profile = None
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=True, record_size_limit=1 << 30)
        try:
            for record in reader.records:
                if isinstance(record, Header):
                    profile = record.profile
                    if profile != rec.PROFILE:
                        raise RecordingError(f"{path} is an MCAP file but not a statrack recording "
                                             f"(profile {profile!r})")
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        raise RecordingError(f"{path}: message on unknown channel {record.channel_id}")
                    topic = channel.topic
                    if topic == topics.CONFIG:
                        config = _json(record.data, path, topic)
                        out.config = config
                    elif topic in topics.PIPELINE:
                        events.append({"topic": topic, **_json(record.data, path, topic)})
                    elif topic == topics.IMAGE:
                        image = _proto(CompressedImage, record.data, path, topic)
                        index = int(image.frame_id.split(":", 1)[1]) if ":" in image.frame_id else len(out.images)
                        out.images[index] = (image.format, image.data)
                    elif topic == topics.TRUTH:
                        truth = _json(record.data, path, topic)
                        out.truth[int(truth["frame_index"])] = truth
                    elif topic == topics.SAFETY:
                        entry = _proto(Log, record.data, path, topic)
                        pending_safety.append((record.log_time, entry.name, entry.message))
                    elif topic in (topics.MAVLINK_IN, topics.MAVLINK_OUT):
                        m = _json(record.data, path, topic)
                        out.mavlink.append({"direction": "in" if topic == topics.MAVLINK_IN else "out",
                                            "unix_time": m["unix_time"], "type": m["type"],
                                            "data": base64.b64decode(m["data"])})
                    elif topic == topics.SUMMARY:
                        out.summary = _json(record.data, path, topic)
                elif isinstance(record, Footer):
                    break
        except RecordingError:
            raise
        except (McapError, ValueError, struct.error, EOFError, OSError, RuntimeError, zstandard.ZstdError) as exc:
            truncated = _describe(exc)  # a cut or damaged record; lz4 raises RuntimeError, zstd ZstdError
        except (KeyError, IndexError, TypeError) as exc:  # a record that parsed but holds garbage
            truncated = f"damaged record ({_describe(exc)})"
        out.bytes_read = f.tell()
    if config is None:
        if truncated:
            raise RecordingError(f"{path} is damaged before its first complete chunk ({truncated}): nothing to replay")
        raise RecordingError(f"{path} is an MCAP file but not a statrack recording (no {topics.CONFIG} message)")
    version = config.get("format_version")
    if not isinstance(version, int) or not isinstance(config.get("wall_time_ns"), int) \
            or not isinstance(config.get("monotonic"), (int, float)):
        raise RecordingError(f"{path}: the run config lacks format_version, wall_time_ns or monotonic")
    if version > rec.FORMAT_VERSION:
        raise RecordingError(f"{path} was written by a newer statrack (format {version}, "
                             f"this one reads {rec.FORMAT_VERSION})")
    if any(not isinstance(e.get("seq"), int) for e in events):
        raise RecordingError(f"{path}: a pipeline event has no integer seq")
    out.truncated = truncated
    if truncated:
        log.warning("%s: read up to the last complete chunk (%s)", path, truncated)
    events.sort(key=lambda e: e["seq"])
    out.safety = [{"t": out.run_time(ns), "kind": kind, "detail": detail} for ns, kind, detail in pending_safety]
    return out


def _describe(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return f"{type(exc).__name__}: {text}" if text != type(exc).__name__ else text


def _json(data: bytes, path: Path, topic: str) -> dict:
    try:
        value = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RecordingError(f"{path}: a {topic} message is not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise RecordingError(f"{path}: a {topic} message is not a JSON object")
    return value


def _proto(cls, data: bytes, path: Path, topic: str):
    try:
        return cls.FromString(data)
    except DecodeError as exc:
        raise RecordingError(f"{path}: a {topic} message is not a valid {cls.DESCRIPTOR.full_name} ({exc})") from None
