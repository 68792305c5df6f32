"""Reading a flight recording lazily: one pass over the file at a time, one chunk in memory.

A recording holds every camera frame (an hour's follow with JPEG frames is about 4 GB), so a
reader that keeps them all cannot replay a long flight. `RecordingStream` reads the run config
when it opens and otherwise nothing: each pass (`messages`, `steps`, `images_for`, `truth_path`)
reads the file from its start with `mcap.stream_reader.StreamReader` (chunk CRCs checked),
which holds one decompressed chunk (1 MB by default) at a time, and yields as it goes.

A pass over a recording cut short (a crash, a full disk) or damaged ends at the first
incomplete or damaged record, as the whole-file reader does (`companion.recording_reader`,
which is built on these passes): `truncated` says where and why, with one warning. Files that
are not MCAP, or MCAP files that are not statrack recordings, raise `RecordingError` when
opened.

The replay's frames come in file order. The recorder writes from one queue in the order the
mission enqueued, and the mission records a frame's image and truth before the tracker's
result on it and numbers the pipeline events (`seq`) in that order, so a pass needs to keep
only the newest frame's image and truth until its pipeline events have gone by.
"""

from __future__ import annotations

import base64
import contextlib
import json
import logging
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Collection, Iterable, Iterator

import cv2
import numpy as np
import zstandard
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Header, Message
from mcap.stream_reader import StreamReader

from . import recording as rec
from . import topics
from .recording import RecordingError

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
ALL_TOPICS: frozenset[str] = frozenset((topics.CONFIG, topics.SUMMARY, topics.IMAGE, topics.TRUTH, topics.SAFETY,
                                        topics.MAVLINK_IN, topics.MAVLINK_OUT, *topics.PIPELINE))
# what a replay reads; raw MAVLink (most of the messages) is skipped without being decoded
REPLAY_TOPICS: frozenset[str] = frozenset((topics.SUMMARY, topics.IMAGE, topics.TRUTH, topics.SAFETY,
                                           *topics.PIPELINE))


@dataclass(frozen=True)
class ReplayStep:
    """One pipeline event with the truth and stored image of its frame (None where the event
    names no frame, or the recording holds none for it). `image` is (format, encoded bytes)."""

    event: dict
    truth: dict | None
    image: tuple[str, bytes] | None


def decode_image(stored: tuple[str, bytes] | None, path: Path, index: int) -> np.ndarray | None:
    """A stored frame as RGB; None for None; RecordingError for bytes that are no image."""
    if stored is None:
        return None
    bgr = cv2.imdecode(np.frombuffer(stored[1], np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise RecordingError(f"{path}: frame {index} is not a decodable {stored[0]} image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def check_magic(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc}") from None
    if head != MAGIC:
        raise RecordingError(f"{path} is not an MCAP file (it does not start with the MCAP magic bytes)")


def check_config(path: Path, config: dict) -> None:
    """The run config is one this reader understands."""
    version = config.get("format_version")
    if not isinstance(version, int) or not isinstance(config.get("wall_time_ns"), int) \
            or not isinstance(config.get("monotonic"), (int, float)):
        raise RecordingError(f"{path}: the run config lacks format_version, wall_time_ns or monotonic")
    if version > rec.FORMAT_VERSION:
        raise RecordingError(f"{path} was written by a newer statrack (format {version}, "
                             f"this one reads {rec.FORMAT_VERSION})")


def check_seq(path: Path, event: dict) -> None:
    if not isinstance(event.get("seq"), int):
        raise RecordingError(f"{path}: a pipeline event has no integer seq")


class RecordingStream:
    """A recording opened for lazy passes. `config` is read on opening; `truncated`, `summary`,
    `safety` and `bytes_read` are known once a pass has reached the end of the file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"recording not found: {self.path}")
        check_magic(self.path)
        self.truncated: str | None = None  # why the last full pass stopped before the end
        self.summary: dict | None = None
        self.safety: list[dict] = []  # {"t", "kind", "detail"}, t in run seconds
        self.bytes_read = 0
        self._warned = False
        self._opened = False  # the run config has been read: passes from now on report what they find
        self.config: dict = self._read_config()
        self._opened = True

    @property
    def complete(self) -> bool:
        return self.truncated is None and self.summary is not None

    @property
    def stores_images(self) -> bool:
        """Whether the run recorded camera frames at all (its config says so)."""
        return self.config.get("recording", {}).get("image_format", "jpeg") != "none"

    def run_time(self, unix_ns: int) -> float:
        """Log time (wall clock, ns) to the run's monotonic seconds."""
        return self.config["monotonic"] + (unix_ns - self.config["wall_time_ns"]) * 1e-9

    # -- passes ---------------------------------------------------------------------------------
    def messages(self, wanted: Collection[str] = ALL_TOPICS) -> Iterator[tuple[str, int, Any]]:
        """One pass from the start: (topic, log time in ns, decoded value) for each message on a
        `wanted` topic, in file order. Values: the JSON object of JSON topics (a pipeline event
        with its "topic" added), (frame index or None, (format, bytes)) for an image, (name,
        message) for a safety event. A pass that reaches the end sets `truncated`, `summary`,
        `safety` and `bytes_read`."""
        channels: dict[int, Channel] = {}
        safety: list[dict] = []
        summary = None
        truncated = None
        with open(self.path, "rb") as f:
            reader = StreamReader(f, validate_crcs=True, record_size_limit=1 << 30)
            try:
                for record in reader.records:
                    if isinstance(record, Header):
                        if record.profile != rec.PROFILE:
                            raise RecordingError(f"{self.path} is an MCAP file but not a statrack recording "
                                                 f"(profile {record.profile!r})")
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        channel = channels.get(record.channel_id)
                        if channel is None:
                            raise RecordingError(f"{self.path}: message on unknown channel {record.channel_id}")
                        topic = channel.topic
                        if topic == topics.SAFETY or topic == topics.SUMMARY or topic in wanted:
                            value = self._decode(topic, record.data)
                            if topic == topics.SAFETY:
                                safety.append({"ns": record.log_time, "kind": value[0], "detail": value[1]})
                            elif topic == topics.SUMMARY:
                                summary = value
                            if topic in wanted:
                                yield topic, record.log_time, value
                    elif isinstance(record, Footer):
                        break
            except RecordingError:
                raise
            except (McapError, ValueError, struct.error, EOFError, OSError, RuntimeError, zstandard.ZstdError) as exc:
                truncated = _describe(exc)  # a cut or damaged record; lz4 raises RuntimeError, zstd ZstdError
            except (KeyError, IndexError, TypeError) as exc:  # a record that parsed but holds garbage
                truncated = f"damaged record ({_describe(exc)})"
            bytes_read = f.tell()
        self.truncated, self.summary, self.bytes_read = truncated, summary, bytes_read
        if not self._opened:  # the pass that looked for the run config: the caller reports
            return
        self.safety = [{"t": self.run_time(s["ns"]), "kind": s["kind"], "detail": s["detail"]} for s in safety]
        if truncated and not self._warned:
            self._warned = True
            log.warning("%s: read up to the last complete chunk (%s)", self.path, truncated)

    def steps(self) -> Iterator[ReplayStep]:
        """The pipeline events in their recorded order, each with its frame's truth and image."""
        images: dict[int, tuple[str, bytes]] = {}
        truths: dict[int, dict] = {}
        last_seq = None
        count = 0
        for topic, _, value in self.messages(REPLAY_TOPICS):
            if topic == topics.IMAGE:
                index, stored = value
                images[count if index is None else index] = stored
                count += 1
            elif topic == topics.TRUTH:
                truths[int(value["frame_index"])] = value
            elif topic in topics.PIPELINE:
                check_seq(self.path, value)
                if last_seq is not None and value["seq"] <= last_seq:
                    raise RecordingError(f"{self.path}: pipeline event {value['seq']} after {last_seq}: "
                                         "the recording is out of order")
                last_seq = value["seq"]
                index = value.get("frame_index")
                if index is None:
                    yield ReplayStep(value, None, None)
                    continue
                index = int(index)
                for held in (images, truths):  # older frames are never named again
                    for k in [k for k in held if k < index]:
                        del held[k]
                yield ReplayStep(value, truths.get(index), images.get(index))

    def images_for(self, indices: Iterable[int]) -> Iterator[np.ndarray | None]:
        """The stored frames of `indices` (ascending, repeats allowed) as RGB, None where a frame
        is not stored: one pass over the images."""
        stored = ((count if index is None else index, image)
                  for count, (_, _, (index, image)) in enumerate(self.messages({topics.IMAGE})))
        have_index, have = -1, None
        last = None
        for want in indices:
            if last is not None and want < last:
                raise RecordingError(f"{self.path}: frames asked for out of order ({want} after {last})")
            last = want
            while have_index < want:
                nxt = next(stored, None)
                if nxt is None:
                    have_index, have = float("inf"), None
                    break
                have_index, have = nxt
            yield decode_image(have, self.path, want) if have_index == want else None

    def truth_path(self) -> np.ndarray:
        """[N, 2] north and east of the true target, one row per recorded frame that has one, in
        time order (a frame's truth recorded twice, on a retarget, counts once: the later)."""
        frames: list[tuple[int, tuple[float, float, float] | None]] = []
        for _, _, truth in self.messages({topics.TRUTH}):
            index, target = int(truth["frame_index"]), truth.get("target_ned")
            row = (float(truth["capture_time"]), float(target[0]), float(target[1])) if target else None
            if frames and frames[-1][0] == index:
                frames[-1] = (index, row)
            else:
                frames.append((index, row))
        rows = sorted((row for _, row in frames if row is not None), key=lambda r: r[0])
        return np.array([r[1:] for r in rows], dtype=float).reshape(-1, 2)

    # -- helpers --------------------------------------------------------------------------------
    def _read_config(self) -> dict:
        config = None
        with contextlib.closing(self.messages({topics.CONFIG})) as found:
            for _, _, value in found:  # the first message the recorder writes: one chunk is read
                config = value
                break
        if config is None:
            if self.truncated:
                raise RecordingError(f"{self.path} is damaged before its first complete chunk ({self.truncated}): "
                                     "nothing to replay")
            raise RecordingError(f"{self.path} is an MCAP file but not a statrack recording "
                                 f"(no {topics.CONFIG} message)")
        check_config(self.path, config)
        self.truncated, self.summary = None, None  # a first pass that stopped at the config says nothing
        return config

    def _decode(self, topic: str, data: bytes) -> Any:
        if topic == topics.IMAGE:
            image = _proto(CompressedImage, data, self.path, topic)
            index = int(image.frame_id.split(":", 1)[1]) if ":" in image.frame_id else None
            return index, (image.format, image.data)
        if topic == topics.SAFETY:
            entry = _proto(Log, data, self.path, topic)
            return entry.name, entry.message
        value = _json(data, self.path, topic)
        if topic == topics.TRUTH:
            int(value["frame_index"])  # a truth names its frame, or the record is damaged
        elif topic in topics.PIPELINE:
            return {"topic": topic, **value}
        elif topic in (topics.MAVLINK_IN, topics.MAVLINK_OUT):
            return {"direction": "in" if topic == topics.MAVLINK_IN else "out", "unix_time": value["unix_time"],
                    "type": value["type"], "data": base64.b64decode(value["data"])}
        return value


def open_recording(path: str | Path) -> RecordingStream:
    """A recording opened for lazy passes (see `RecordingStream`)."""
    return RecordingStream(path)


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
