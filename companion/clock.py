"""The companion's one clock: everything that reads time or waits reads and waits through it.

Two clocks share one small interface (`now`, `sleep`, `sleep_until`, `charge`, `participant`,
`start_thread`, `join`):

- `MonotonicClock`: the monotonic wall clock, what flies a real vehicle (and the default).
- `LockstepClock`: simulated time, advanced in fixed steps by the companion together with the
  embedded simulator in lockstep (`statrack sim --lockstep`). Time moves only when every thread
  of the companion that takes part (the mission's main thread and its setpoint thread) is
  waiting on the clock; one of them runs at a time, the earliest to wake first and, at the same
  instant, the first registered; the tracker's work is charged a fixed latency in simulated
  time. So the same seed gives the same flight on any machine, however slow or busy.

How a step works with the simulator (the lockstep channel is MAVLink on the existing links):
each lockstep endpoint (the pymavlink vehicle link, the simulated camera's link) sends
SYSTEM_TIME with `time_boot_ms` = the time it may advance to, after everything the companion
sent in the step before; the simulator steps its physics and timers until every lockstep link
has allowed that time, sends the telemetry due on the way, and closes the step with its own
SYSTEM_TIME (`time_boot_ms` = its time) on each of those links. The clock waits until each
endpoint's receiver has handled its link up to that marker, so all telemetry of the step has
been handled before any companion thread runs again. This is the scheme of PX4's lockstep with its
simulators (the autopilot's clock advances only with the simulator's sensor messages) and of
ArduPilot's JSON/SITL interface, seen from the other side: here the simulator waits for the
companion.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from typing import Callable, Iterator, Protocol

from tracker.errors import StatrackError

log = logging.getLogger(__name__)


class LockstepError(StatrackError, RuntimeError):
    """The simulator stopped answering a lockstep step (it died, or the link is gone): the
    mission ends like on a lost link, and the CLI prints it as one line."""


class LockstepEndpoint(Protocol):
    """A MAVLink link of the companion that takes part in lockstep."""

    def lockstep_request(self, t_ms: int) -> None:
        """Allow the simulator to advance to t_ms (sends SYSTEM_TIME)."""

    def lockstep_marker(self, t_ms: int, wait_s: float) -> int:
        """The newest end-of-step marker the link has handled, in ms, after waiting up to wait_s
        for one at t_ms or later."""


class MonotonicClock:
    """The monotonic wall clock. Threads are ordinary threads; nothing is charged."""

    simulated = False

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)

    def sleep_until(self, t: float) -> None:
        self.sleep(t - time.monotonic())

    def charge(self, started_at: float) -> None:
        """Work that began at `started_at` is done: on the wall clock it took what it took."""

    @contextlib.contextmanager
    def participant(self) -> Iterator[None]:
        yield

    def start_thread(self, target: Callable[[], None], name: str) -> threading.Thread:
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        return thread

    def join(self, thread: threading.Thread, timeout: float) -> None:
        thread.join(timeout)


class LockstepClock:
    """Simulated time in integer milliseconds, advanced with the simulator from one wake-up of a
    participant to the next (the simulator's physics steps `step_ms` at a time meanwhile).

    `latency_s` is what `charge` costs a piece of work (the tracker on one frame): the thread
    doing it waits until its start plus that latency before its result takes effect, whatever
    the work took on the wall clock.
    """

    simulated = True

    def __init__(self, step_ms: int = 10, latency_s: float = 0.0, wall_timeout_s: float = 20.0,
                 max_advance_ms: int = 1000) -> None:
        if step_ms < 1:
            raise ValueError("step_ms must be at least 1")
        if not (latency_s >= 0 and math.isfinite(latency_s)):
            raise ValueError(f"latency must be a finite number >= 0, got {latency_s!r}")
        self.step_ms = int(step_ms)
        # one exchange with the simulator runs up to the next wake-up (its physics steps 10 ms at a
        # time meanwhile), at most this far
        self.max_advance_ms = max(int(max_advance_ms), self.step_ms)
        self.latency_s = float(latency_s)
        self.wall_timeout_s = wall_timeout_s
        self.endpoints: list[LockstepEndpoint] = []
        self.steps = 0
        self._now_ms = 0
        self._cv = threading.Condition()
        self._order: list[threading.Thread] = []          # participants, in registration order
        self._wake: dict[threading.Thread, int] = {}      # waiting participants -> wake time (ms)
        self._holder: threading.Thread | None = None      # the participant that runs now
        self._failure: BaseException | None = None

    # -- time ---------------------------------------------------------------------------------
    def now(self) -> float:
        return self._now_ms / 1000.0

    def add_endpoint(self, endpoint: LockstepEndpoint) -> None:
        with self._cv:
            self.endpoints.append(endpoint)

    def sleep(self, seconds: float) -> None:
        self.sleep_until(self.now() + max(seconds, 0.0))

    def sleep_until(self, t: float) -> None:
        me = threading.current_thread()
        with self._cv:
            if me not in self._order:
                # not a lockstep thread (a library's worker): it must not hold simulated time up
                self._cv.release()
                try:
                    time.sleep(0.001)
                finally:
                    self._cv.acquire()
                return
            self._raise_if_failed()
            self._wake[me] = max(int(math.ceil(t * 1000.0 - 1e-6)), self._now_ms)
            if self._holder == me:
                self._holder = None
            self._dispatch()
            while self._holder != me:
                if self._failure is not None:
                    self._wake.pop(me, None)
                    self._raise_if_failed()
                self._cv.wait(0.5)
            self._wake.pop(me, None)

    def charge(self, started_at: float) -> None:
        self.sleep_until(started_at + self.latency_s)

    # -- participants ---------------------------------------------------------------------------
    @contextlib.contextmanager
    def participant(self) -> Iterator[None]:
        """The calling thread takes part in lockstep for the duration of the block."""
        me = threading.current_thread()
        with self._cv:
            if me not in self._order:
                self._order.append(me)
            self._wake[me] = self._now_ms
            self._dispatch()
            while self._holder != me:
                if self._failure is not None:
                    self._wake.pop(me, None)
                    self._order.remove(me)
                    self._raise_if_failed()
                self._cv.wait(0.5)
            self._wake.pop(me, None)
        try:
            yield
        finally:
            self._leave(me)

    def start_thread(self, target: Callable[[], None], name: str) -> threading.Thread:
        """A new participant, registered before it starts so that time cannot move without it."""

        def run() -> None:
            me = threading.current_thread()
            with self._cv:
                while self._holder != me and self._failure is None:
                    self._cv.wait(0.5)
                self._wake.pop(me, None)
            try:
                if self._failure is None:
                    target()
            finally:
                self._leave(me)

        thread = threading.Thread(target=run, name=name, daemon=True)
        with self._cv:
            self._order.append(thread)
            self._wake[thread] = self._now_ms  # due now, after the participants registered before it
        thread.start()
        return thread

    def join(self, thread: threading.Thread, timeout: float) -> None:
        """Wait for a participant to finish, letting simulated time run meanwhile."""
        end = self.now() + timeout
        while thread.is_alive() and self.now() < end:
            with self._cv:
                gone = thread not in self._order
            if gone:  # it has left lockstep and is only ending: no more simulated time for it
                thread.join(timeout)
                return
            self.sleep(self.step_ms / 1000.0)

    def _leave(self, me: threading.Thread) -> None:
        with self._cv:
            if me in self._order:
                self._order.remove(me)
            self._wake.pop(me, None)
            if self._holder == me:
                self._holder = None
            self._dispatch()

    # -- scheduling (always with self._cv held) -------------------------------------------------
    def _raise_if_failed(self) -> None:
        if self._failure is not None:
            raise LockstepError(str(self._failure))

    def _dispatch(self) -> None:
        """Hand the turn to the next participant, advancing simulated time while all wait."""
        if self._holder is not None or self._failure is not None:
            return
        while self._order:
            if any(p not in self._wake for p in self._order):
                return  # a participant between its turn and its next wait: it still runs
            due = [p for p in self._order if self._wake[p] <= self._now_ms]
            if due:
                self._holder = due[0]
                self._cv.notify_all()
                return
            try:
                self._advance(min(min(self._wake.values()), self._now_ms + self.max_advance_ms))
            except Exception as exc:  # the simulator died or a link broke: every participant learns it
                log.error("lockstep: %s", exc)
                self._failure = exc
                self._cv.notify_all()
                return

    def _advance(self, target_ms: int) -> None:
        if not self.endpoints:
            self._now_ms = target_ms  # nothing to step with: pure simulated time (tests of the clock)
            self.steps += 1
            return
        for endpoint in self.endpoints:
            endpoint.lockstep_request(target_ms)
        # an unanswered request is sent again: a UDP client's first datagrams go nowhere until it
        # has heard from the simulator, and the simulator keeps the largest allowance it has seen
        deadline = time.monotonic() + self.wall_timeout_s
        # every unanswered endpoint again, not only the one waited on: a simulator that starts time
        # only when all its lockstep links have joined answers none until the last one has
        reached = []
        for endpoint in self.endpoints:
            while (marker := endpoint.lockstep_marker(target_ms, 0.2)) < target_ms:
                if time.monotonic() > deadline:
                    raise LockstepError(f"no answer from the simulator to the lockstep step to {target_ms} ms "
                                        f"within {self.wall_timeout_s:.0f} s ({type(endpoint).__name__})")
                for other in self.endpoints:
                    if other.lockstep_marker(target_ms, 0.0) < target_ms:
                        other.lockstep_request(target_ms)
            reached.append(marker)
        # the simulator may be ahead (a companion joining a lockstep simulator late): follow its time
        self._now_ms = min(reached)
        self.steps += 1

