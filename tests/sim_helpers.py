"""Start the embedded simulator as a real process on loopback, as `statrack fly --sim` does (with
the product's own launcher), and talk to it with pymavlink."""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from companion.commands.sim import free_port, start_simulator, stop_simulator  # noqa: E402, F401


@contextlib.contextmanager
def simulator(autopilot: str, url: str, log_path: Path, *extra: str, killed_by_test: bool = False):
    """The simulator process; on exit it is stopped with SIGTERM and must shut down cleanly
    (unless the test itself killed it)."""
    proc = start_simulator(autopilot, [url], extra, log_path=log_path)
    try:
        yield proc
    finally:
        code = stop_simulator(proc)
        if code is None:
            raise AssertionError("the simulator did not stop on SIGTERM")
        text = log_path.read_text()
        if not (killed_by_test and code == -9):
            assert code == 0, f"simulator exited with {code}:\n{text[-3000:]}"
        assert "Traceback" not in text, text[-3000:]


class Client:
    """A pymavlink client that acts on the newest state: the queue is drained, since pymavlink's
    `recv_match` returns the oldest queued message of a type."""

    def __init__(self, url: str, sysid: int = 255) -> None:
        # tcp: ten one-second tries while the simulator process starts (pymavlink's default is 3)
        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=190, retries=10)
        self.target = (1, 1)
        self.autopilot_heartbeat = None

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            while (msg := self.conn.recv_msg()) is not None:
                if msg.get_type() == "HEARTBEAT" and msg.autopilot != 8:  # not a routed companion/camera one
                    self.autopilot_heartbeat = msg
            if time.monotonic() >= end:
                return
            time.sleep(0.01)

    def wait_heartbeat(self, timeout: float = 15.0):
        hb = self.conn.wait_heartbeat(timeout=timeout)
        assert hb is not None, "no heartbeat from the simulator"
        return hb

    def latest(self, kind: str):
        self.pump()
        if kind == "HEARTBEAT":
            return self.autopilot_heartbeat
        return self.conn.messages.get(kind)

    def wait_until(self, predicate, timeout: float, step=None, what: str = "condition"):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if step:
                step()
            self.pump(0.05)
            value = predicate()
            if value:
                return value
        raise AssertionError(f"timed out waiting for {what}")

    def command(self, command: int, *params: float, timeout: float = 5.0, tries: int = 3) -> int:
        """Send and wait for the ACK, resending unanswered commands as MAVSDK does (confirmation counts up)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.pump()
        for attempt in range(tries):
            self.conn.mav.command_long_send(*self.target, command, attempt, *p)
            end = time.monotonic() + timeout / tries
            while time.monotonic() < end:
                ack = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
                if ack is not None and ack.command == command:
                    return int(ack.result)
        raise AssertionError(f"no COMMAND_ACK for command {command}")

    def velocity(self, vx: float, vy: float, vz: float, frame: int = 1, mask: int = 3527, yaw_rate: float = 0.0) -> None:
        self.conn.mav.set_position_target_local_ned_send(0, *self.target, frame, mask, 0, 0, 0, vx, vy, vz,
                                                         0, 0, 0, 0, yaw_rate)

    def close(self) -> None:
        self.conn.close()
