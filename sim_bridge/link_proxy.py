"""A bad radio between the companion and the autopilot: UDP and TCP proxies that lose, delay,
jitter (and so reorder) and cut MAVLink traffic, in both directions, from a seed.

They stand where a telemetry radio or a congested Wi-Fi link would, outside the drone's
computer (so in sim_bridge/), and carry whatever the two sides send; neither side knows they
are there. The fault matrix (`statrack faults`) and the tests put them between the embedded
simulator and the companion.

- `UdpProxy(listen_port, forward_port)`: the autopilot sends to `listen_port` (as PX4 sends to
  its API port); datagrams go on to `forward_port` on loopback, where the companion listens, and
  the companion's replies go back to wherever the autopilot's datagrams came from.
- `TcpProxy(listen_port, server_port)`: the companion connects to `listen_port`; the proxy
  connects to the autopilot's TCP server (as ArduPilot serves 5760) and copies bytes both ways.
  TCP loses nothing by design, so loss does not apply; delay and cuts (a stalled stream) do.

`Impairment` says what happens to traffic; `cut()` / `restore()` drop everything (UDP) or stall
everything (TCP) until restored. Delays are on the wall clock: a radio's delay is real time,
and in lockstep the simulator simply waits for what is late.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import select
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Impairment:
    """Per direction: the share of datagrams lost, a fixed delay and a uniform jitter on top (a
    jitter larger than the spacing of packets reorders them)."""

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.loss <= 1.0):
            raise ValueError(f"loss must be in [0, 1], got {self.loss!r}")
        if not (self.delay_s >= 0 and self.jitter_s >= 0 and math.isfinite(self.delay_s + self.jitter_s)):
            raise ValueError("delay and jitter must be finite and >= 0")


class _Pending:
    """Datagrams waiting for their delivery time, in time order (ties in arrival order)."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, bytes, tuple]] = []
        self._count = itertools.count()

    def push(self, at: float, data: bytes, to: tuple) -> None:
        heapq.heappush(self._heap, (at, next(self._count), data, to))

    def due(self, now: float) -> list[tuple[bytes, tuple]]:
        out = []
        while self._heap and self._heap[0][0] <= now:
            _, _, data, to = heapq.heappop(self._heap)
            out.append((data, to))
        return out

    def next_time(self) -> float | None:
        return self._heap[0][0] if self._heap else None


class UdpProxy:
    """Autopilot --(listen_port)--> proxy --(forward_port)--> companion, and back."""

    def __init__(self, listen_port: int, forward_port: int, to_companion: Impairment = Impairment(),
                 to_autopilot: Impairment = Impairment(), seed: int = 0, host: str = "127.0.0.1") -> None:
        self.to_companion, self.to_autopilot = to_companion, to_autopilot
        self._rng = np.random.default_rng(seed)
        self._outer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the autopilot
        self._outer.bind((host, listen_port))
        self._inner = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the companion
        self._inner.bind((host, 0))
        self._companion = (host, forward_port)
        self._autopilot: tuple | None = None
        self._pending = _Pending()
        self._cut = threading.Event()
        self._stop = threading.Event()
        self.counts = {"to_companion": 0, "to_autopilot": 0, "lost": 0, "cut": 0}
        self._thread = threading.Thread(target=self._run, name="udp-proxy", daemon=True)
        self._thread.start()

    def cut(self) -> None:
        """Drop everything, both ways, until `restore()` (a radio out of range)."""
        self._cut.set()

    def restore(self) -> None:
        self._cut.clear()

    def _schedule(self, data: bytes, to: tuple, impairment: Impairment, key: str) -> None:
        if self._cut.is_set():
            self.counts["cut"] += 1
            return
        if impairment.loss and self._rng.random() < impairment.loss:
            self.counts["lost"] += 1
            return
        delay = impairment.delay_s + (self._rng.uniform(0, impairment.jitter_s) if impairment.jitter_s else 0.0)
        self.counts[key] += 1
        self._pending.push(time.monotonic() + delay, data, to)

    def _run(self) -> None:
        while not self._stop.is_set():
            nxt = self._pending.next_time()
            timeout = 0.05 if nxt is None else min(0.05, max(0.0, nxt - time.monotonic()))
            try:
                ready, _, _ = select.select([self._outer, self._inner], [], [], timeout)
            except (OSError, ValueError):
                return
            for sock in ready:
                try:
                    data, sender = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self._outer:
                    self._autopilot = sender
                    self._schedule(data, self._companion, self.to_companion, "to_companion")
                elif self._autopilot is not None:
                    self._schedule(data, self._autopilot, self.to_autopilot, "to_autopilot")
            for data, to in self._pending.due(time.monotonic()):
                sock = self._inner if to == self._companion else self._outer
                try:
                    sock.sendto(data, to)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for sock in (self._outer, self._inner):
            sock.close()


class TcpProxy:
    """Companion --(listen_port)--> proxy --> the autopilot's TCP server on `server_port`.

    One client at a time (as a serial-over-TCP autopilot port takes); a new client replaces the
    old. Each chunk is delivered after the direction's delay and jitter, in order (TCP keeps
    order); `cut()` stalls both directions, and what was sent meanwhile arrives on `restore()`,
    as after a radio's retransmissions."""

    def __init__(self, listen_port: int, server_port: int, to_companion: Impairment = Impairment(),
                 to_autopilot: Impairment = Impairment(), seed: int = 0, host: str = "127.0.0.1") -> None:
        if to_companion.loss or to_autopilot.loss:
            raise ValueError("TCP loses nothing: use delay, jitter and cut()")
        self.to_companion, self.to_autopilot = to_companion, to_autopilot
        self._rng = np.random.default_rng(seed)
        self.host, self.server_port = host, server_port
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind((host, listen_port))
        self._listener.listen(1)
        self._cut = threading.Event()
        self._stop = threading.Event()
        self.counts = {"to_companion": 0, "to_autopilot": 0}
        self._thread = threading.Thread(target=self._run, name="tcp-proxy", daemon=True)
        self._thread.start()

    def cut(self) -> None:
        self._cut.set()

    def restore(self) -> None:
        self._cut.clear()

    def _run(self) -> None:
        client = server = None
        queues = {"to_companion": [], "to_autopilot": []}  # (deliver at, bytes), in order
        while not self._stop.is_set():
            socks = [self._listener] + [s for s in (client, server) if s is not None]
            try:
                ready, _, _ = select.select(socks, [], [], 0.01)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            for sock in ready:
                if sock is self._listener:
                    new, _ = self._listener.accept()
                    for old in (client, server):
                        if old is not None:
                            old.close()
                    client, queues = new, {"to_companion": [], "to_autopilot": []}
                    try:
                        server = socket.create_connection((self.host, self.server_port), timeout=5.0)
                    except OSError as exc:
                        log.warning("tcp proxy: cannot reach the autopilot on %d: %s", self.server_port, exc)
                        client.close()
                        client = server = None
                    continue
                try:
                    data = sock.recv(65536)
                except OSError:
                    data = b""
                if not data:  # one side closed: close the other
                    for s in (client, server):
                        if s is not None:
                            s.close()
                    client = server = None
                    break
                key = "to_autopilot" if sock is client else "to_companion"
                imp = self.to_autopilot if key == "to_autopilot" else self.to_companion
                delay = imp.delay_s + (self._rng.uniform(0, imp.jitter_s) if imp.jitter_s else 0.0)
                last = queues[key][-1][0] if queues[key] else 0.0
                queues[key].append((max(now + delay, last), data))  # in order, whatever the jitter
            if self._cut.is_set() or client is None:
                continue
            for key, out in (("to_companion", client), ("to_autopilot", server)):
                q = queues[key]
                while q and q[0][0] <= now:
                    _, data = q.pop(0)
                    try:
                        out.sendall(data)
                        self.counts[key] += len(data)
                    except OSError:
                        break
        for s in (client, server):
            if s is not None:
                s.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._listener.close()
