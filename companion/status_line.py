"""The live status of a flight for the person running `statrack fly`: in a terminal one line kept
up to date in place; when the output is a file or a pipe, a log line every few seconds instead
(a rewritten line would fill a log with carriage returns).

It only reads `Mission.status()`; it takes no part in the flight, and in lockstep it is no
participant: it shows simulated time as it passes, at the wall clock's pace of the display.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from typing import Callable, TextIO

log = logging.getLogger("companion.status")


def _num(value, fmt: str, unit: str = "") -> str:
    return "-" if value is None else f"{value:{fmt}}{unit}"


def format_status(status: dict, fps: float | None) -> str:
    """One line: phase, mission time, frames per second, score, distance, setpoint, safety action."""
    sp = status.get("setpoint")
    setpoint = "-" if sp is None else f"v=({sp[0]:+.1f},{sp[1]:+.1f},{sp[2]:+.1f}) m/s"
    return (f"{status.get('phase', '?'):<8} t={status.get('t', 0.0):6.1f}s  {_num(fps, '4.1f', ' fps')}  "
            f"score {_num(status.get('score'), '.2f')}  target {_num(status.get('distance_m'), '5.1f', ' m')}  "
            f"{setpoint}  safety {status.get('action') or '-'}")


class StatusLine:
    """Shows `read_status()` every `interval_s` (terminal) or `log_every_s` (not a terminal)."""

    def __init__(self, read_status: Callable[[], dict], stream: TextIO | None = None, interval_s: float = 0.5,
                 log_every_s: float = 5.0) -> None:
        self.read_status = read_status
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.period = interval_s if self.tty else log_every_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="status-line", daemon=True)
        self._last: tuple[float, int] | None = None  # (wall time, frames) of the previous line

    def start(self) -> "StatusLine":
        self._thread.start()
        return self

    def _fps(self, frames: int) -> float | None:
        now = time.monotonic()
        last, self._last = self._last, (now, frames)
        if last is None or now <= last[0]:
            return None
        return (frames - last[1]) / (now - last[0])

    def show_once(self) -> str:
        status = self.read_status()
        line = format_status(status, self._fps(int(status.get("frames", 0))))
        if self.tty:
            self.stream.write("\r\033[K" + line)
            self.stream.flush()
        else:
            log.info("%s", line)
        return line

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            try:
                self.show_once()
            except Exception as exc:  # a display must never take the flight down
                log.debug("status line: %s", exc)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.tty:
            self.stream.write("\r\033[K")
            self.stream.flush()
