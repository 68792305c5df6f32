"""MAVLink telemetry logs (.tlog): write both directions of the companion's link, read them back.

A .tlog is the format QGroundControl, MAVProxy and MAVExplorer read: each message preceded by
its 64-bit big-endian receive time in microseconds. pymavlink's own `logfile` misses messages
on UDP links (mavudp.recv_msg does not write it), so the link's receive thread hands every
message to the tap and pymavlink's send callback gives it the sent ones; both go to the .tlog
and to the flight recording when there is one.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from .recording import RecordingError


def _msgid(frame: bytes) -> int:
    if len(frame) >= 10 and frame[0] == 0xFD:  # MAVLink 2: 24-bit id at bytes 7..9
        return frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[5]
    return -1


class MavlinkTap:
    """Attach to a pymavlink connection: every message in and out goes to a .tlog and/or a recorder."""

    def __init__(self, tlog_path: str | Path | None = None, recorder: Any = None) -> None:
        self.tlog_path = Path(tlog_path) if tlog_path else None
        self.recorder = recorder
        self._lock = threading.Lock()
        self._file = None
        if self.tlog_path is not None:
            try:
                self.tlog_path.parent.mkdir(parents=True, exist_ok=True)
                self._file = open(self.tlog_path, "wb")
            except OSError as exc:
                raise RecordingError(f"cannot create telemetry log {self.tlog_path}: {exc}") from None
        self.messages_in = self.messages_out = 0

    def received(self, mavmsg: Any) -> None:
        self._log("in", int(getattr(mavmsg, "_timestamp", time.time()) * 1e6) & ~3, bytes(mavmsg.get_msgbuf()))

    def sent(self, mavmsg: Any, *args: Any, **kwargs: Any) -> None:
        self._log("out", int(time.time() * 1e6) & ~3, bytes(mavmsg.get_msgbuf()))

    def _log(self, direction: str, usec: int, frame: bytes) -> None:
        with self._lock:
            if direction == "in":
                self.messages_in += 1
            else:
                self.messages_out += 1
            if self._file is not None:
                self._file.write(struct.pack(">Q", usec) + frame)
        if self.recorder is not None:
            self.recorder.mavlink(direction, usec * 1e-6, frame, str(_msgid(frame)))

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


def read_tlog(path: str | Path) -> dict[str, np.ndarray]:
    """Vehicle telemetry from a .tlog: time (unix s), altitude, ground speed, position and mode changes."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"telemetry log not found: {path}")
    try:
        log = mavutil.mavlink_connection(str(path), notimestamps=False, robust_parsing=True)
    except Exception as exc:
        raise RecordingError(f"cannot open {path} as a MAVLink telemetry log: {exc}") from None
    rows: dict[str, list] = {"t": [], "alt": [], "speed": [], "north": [], "east": []}
    modes: list[tuple[float, int]] = []
    messages = 0
    try:
        while True:
            msg = log.recv_match(blocking=False)
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            messages += 1
            if kind == "LOCAL_POSITION_NED":
                rows["t"].append(msg._timestamp)
                rows["alt"].append(-msg.z)
                rows["speed"].append(float(np.hypot(msg.vx, msg.vy)))
                rows["north"].append(msg.x)
                rows["east"].append(msg.y)
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                if not modes or modes[-1][1] != msg.custom_mode:
                    modes.append((msg._timestamp, int(msg.custom_mode)))
    except (struct.error, ValueError, OSError) as exc:
        if messages == 0:
            raise RecordingError(f"{path} is not a MAVLink telemetry log: {exc}") from None
    finally:
        log.close()
    if messages == 0:
        raise RecordingError(f"{path} holds no MAVLink messages: not a telemetry log")
    out = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    out["messages"] = np.asarray(messages)
    out["mode_t"] = np.asarray([m[0] for m in modes], dtype=float)
    out["mode"] = np.asarray([m[1] for m in modes], dtype=float)
    return out
