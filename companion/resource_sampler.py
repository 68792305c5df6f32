"""What a long flight costs the computer: the companion process's resident memory, its thread
count and its open file descriptors, sampled at fixed steps of mission time, plus the size of
the files it writes (the recording) and, where given, another process's memory (the simulator).

A soak test needs these per simulated minute to tell a leak (something that grows with flight
time) from a fixed cost. The sampler is a flight observer like `companion.truth_score.TruthScore`:
the mission hands it each setpoint tick with its clock's time, so the samples are taken on the
mission clock (simulated minutes in lockstep) and the mission knows nothing about soaks.

Linux `/proc` is read directly (no dependency); elsewhere the counts are None and the memory is
the peak from `resource` (a lower bound on growth, not the current value).
"""

from __future__ import annotations

import logging
import os
import threading
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

log = logging.getLogger(__name__)

PROC_SELF = Path("/proc/self")


@dataclass(frozen=True)
class ProcessUsage:
    """One reading of a process: resident set (MB), OS threads, open descriptors (None: unknown)."""

    rss_mb: float | None
    threads: int | None
    fds: int | None


def _status_fields(status: Path) -> dict[str, str]:
    fields: dict[str, str] = {}
    with open(status) as f:
        for line in f:
            key, _, value = line.partition(":")
            fields[key] = value.strip()
    return fields


def process_usage(proc: Path = PROC_SELF) -> ProcessUsage:
    """RSS, threads and descriptors of the process whose /proc directory is `proc`.

    VmRSS and Threads come from `status`; descriptors are the entries of `fd` (the listing's own
    descriptor counts as one, the same in every reading, so differences are exact)."""
    try:
        fields = _status_fields(proc / "status")
    except OSError:
        if proc != PROC_SELF:
            return ProcessUsage(None, None, None)  # the other process has gone
        import resource  # not Linux: the peak is all that is portable

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return ProcessUsage(peak / 1024.0 if os.uname().sysname != "Darwin" else peak / 2**20,
                            threading.active_count(), None)
    rss_kb = fields.get("VmRSS", "").split()
    threads = fields.get("Threads")
    try:
        fds = len(os.listdir(proc / "fd"))
    except OSError:
        fds = None
    return ProcessUsage(float(rss_kb[0]) / 1024.0 if rss_kb else None,
                        int(threads) if threads else None, fds)


def peak_rss_mb() -> float:
    """This process's peak resident set so far, MB: VmHWM, the high-water mark of its own memory
    map. Not `ru_maxrss` on Linux: a process started by a big one (pytest with torch loaded)
    inherits its parent's figure there, which hides any smaller peak of its own."""
    try:
        hwm = _status_fields(PROC_SELF / "status").get("VmHWM", "").split()
        if hwm:
            return float(hwm[0]) / 1024.0
    except OSError:
        pass
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024.0 if os.uname().sysname != "Darwin" else peak / 2**20


def file_bytes(path: Path | None) -> int | None:
    """The size of `path` on disk now (a file being written grows chunk by chunk); None if absent."""
    if path is None:
        return None
    try:
        return path.stat().st_size
    except OSError:
        return None


@dataclass(frozen=True)
class ResourceSample:
    """One sample: `t` seconds of mission time after the first tick, this process's usage, the
    watched file's size, and the memory of each other watched process (MB, by name)."""

    t: float
    rss_mb: float | None
    threads: int | None
    fds: int | None
    file_bytes: int | None
    others_rss_mb: dict[str, float | None]

    def to_dict(self) -> dict:
        return asdict(self)


class ResourceSampler:
    """A flight observer that samples every `interval_s` seconds of mission time, from the first
    tick it sees (the follow's start) on; the first sample is taken at that tick.

    `watch_file`: a file whose size is sampled (the recording). `others`: name -> pid of other
    processes whose RSS is sampled too (the simulator). `read` and `size` are injectable so a
    test can count what would be read without a real process."""

    def __init__(self, interval_s: float, watch_file: str | Path | None = None,
                 others: Mapping[str, int] | None = None,
                 read: Callable[[Path], ProcessUsage] = process_usage,
                 size: Callable[[Path | None], int | None] = file_bytes) -> None:
        if not interval_s > 0:
            raise ValueError(f"the sampling interval must be positive, got {interval_s!r}")
        self.interval_s = float(interval_s)
        self.watch_file = Path(watch_file) if watch_file is not None else None
        self.others = dict(others or {})
        self._read, self._size = read, size
        self._lock = threading.Lock()
        self._t0: float | None = None
        self._next = 0  # the index of the next sample due
        self.samples: list[ResourceSample] = []

    def frame(self, truth: Any, box: Sequence[float] | None, initial: bool = False) -> None:
        """Frames cost nothing to watch: sampling follows the tick clock only."""

    def tick(self, t: float, position_ned: Sequence[float]) -> None:
        with self._lock:
            if self._t0 is None:
                self._t0 = float(t)
            elapsed = float(t) - self._t0
            # a microsecond's slack: simulated time is whole milliseconds, the interval need not be
            if elapsed + 1e-6 < self._next * self.interval_s:
                return
            self._next = int((elapsed + 1e-6) // self.interval_s) + 1
            sample = self.take(elapsed)
            self.samples.append(sample)
        log.info("resources t=%.0f s rss=%s MB threads=%s fds=%s file=%s bytes", sample.t,
                 _fmt(sample.rss_mb), sample.threads, sample.fds, sample.file_bytes)

    def take(self, t: float) -> ResourceSample:
        """One sample now, labelled `t` (seconds of mission time)."""
        usage = self._read(PROC_SELF)
        others = {name: self._read(Path("/proc") / str(pid)).rss_mb for name, pid in self.others.items()}
        return ResourceSample(round(t, 3), usage.rss_mb, usage.threads, usage.fds, self._size(self.watch_file),
                              others)

    def report(self) -> dict:
        with self._lock:
            return {"resources": {"interval_s": self.interval_s,
                                  "file": str(self.watch_file) if self.watch_file is not None else None,
                                  "samples": [s.to_dict() for s in self.samples]}}


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"
