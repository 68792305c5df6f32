"""MAVLink telemetry logs (.tlog): write both directions of the companion's link, read them back.

A .tlog is the format QGroundControl, MAVProxy and MAVExplorer read: each message preceded by
its 64-bit big-endian receive time in microseconds. pymavlink's own `logfile` misses messages
on UDP links (mavudp.recv_msg does not write it), so the link's receive thread hands every
message to the tap and pymavlink's send callback gives it the sent ones; both go to the .tlog
and to the flight recording when there is one.
"""

from __future__ import annotations

import logging
import queue
import struct
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from .recording import RecordingError

log = logging.getLogger(__name__)


class MavlinkTap:
    """Every message in and out of a pymavlink link, to a .tlog and/or a flight recording.

    Called from the link's receive thread and from every thread that sends (the setpoint loop
    included), so it only enqueues: a writer thread does the file I/O, and nothing here raises
    into the link (a full disk stops the .tlog, with one error in the log, not the link)."""

    def __init__(self, tlog_path: str | Path | None = None, recorder: Any = None) -> None:
        self.tlog_path = Path(tlog_path) if tlog_path else None
        self.recorder = recorder
        self._file = None
        if self.tlog_path is not None:
            try:
                self.tlog_path.parent.mkdir(parents=True, exist_ok=True)
                self._file = open(self.tlog_path, "wb")
            except OSError as exc:
                raise RecordingError(f"cannot create telemetry log {self.tlog_path}: {exc}") from None
        self.messages_in = self.messages_out = 0
        self.error: str | None = None
        self._queue: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._write_loop, name="tlog", daemon=True)
        self._thread.start()

    def received(self, mavmsg: Any) -> None:
        self._log("in", int(getattr(mavmsg, "_timestamp", time.time()) * 1e6) & ~3, mavmsg)

    def sent(self, mavmsg: Any, *args: Any, **kwargs: Any) -> None:
        self._log("out", int(time.time() * 1e6) & ~3, mavmsg)

    def _log(self, direction: str, usec: int, mavmsg: Any) -> None:
        try:
            frame, msgid = bytes(mavmsg.get_msgbuf()), mavmsg.get_msgId()
        except Exception:  # a message pymavlink could not pack: nothing to log
            return
        if direction == "in":
            self.messages_in += 1
        else:
            self.messages_out += 1
        self._queue.put((direction, usec, frame, msgid))

    def _write_loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                break
            direction, usec, frame, msgid = item
            if self._file is not None and self.error is None:
                try:
                    self._file.write(struct.pack(">Q", usec) + frame)
                except OSError as exc:
                    self.error = str(exc)
                    log.error("telemetry log %s stopped: %s", self.tlog_path, exc)
            if self.recorder is not None:
                self.recorder.mavlink(direction, usec * 1e-6, frame, str(msgid))

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=10.0)
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass
            self._file = None


def read_tlog(path: str | Path) -> dict[str, np.ndarray]:
    """Vehicle telemetry from a .tlog: time (unix s), altitude, ground speed, position and mode changes."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"telemetry log not found: {path}")
    try:
        mlog = mavutil.mavlink_connection(str(path), notimestamps=False, robust_parsing=True)
    except Exception as exc:
        raise RecordingError(f"cannot open {path} as a MAVLink telemetry log: {exc}") from None
    rows: dict[str, list] = {"t": [], "alt": [], "speed": [], "north": [], "east": []}
    modes: list[tuple[float, int]] = []
    messages = 0
    try:
        while True:
            msg = mlog.recv_match(blocking=False)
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
        mlog.close()
    if messages == 0:
        raise RecordingError(f"{path} holds no MAVLink messages: not a telemetry log")
    out = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    out["messages"] = np.asarray(messages)
    out["mode_t"] = np.asarray([m[0] for m in modes], dtype=float)
    out["mode"] = np.asarray([m[1] for m in modes], dtype=float)
    return out
