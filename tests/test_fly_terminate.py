"""SIGTERM during a flight (a service manager stopping the companion, `kill`): the vehicle is told
to hold, the report of what was flown is written, the program exits with 143, and the simulator
it started does not outlive it."""

import json
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found += [int(p) for p in text]
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def test_sigterm_in_the_follow_holds_and_stops_the_simulator(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "fly", "--sim", "--lockstep", "--tracker", "truth",
                             "--seconds", "120", "--no-record", "--report", str(tmp_path / "report.json")],
                            stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stderr], daemon=True).start()
    seen: list[str] = []
    deadline = time.monotonic() + 120.0
    try:
        while not any("target acquired" in line for line in seen):
            assert time.monotonic() < deadline, "the follow never began:\n" + "".join(seen[-30:])
            assert proc.poll() is None, "the flight ended early:\n" + "".join(seen[-30:])
            try:
                seen.append(lines.get(timeout=0.5))
            except queue.Empty:
                pass
        simulators = _children(proc.pid)
        assert simulators, "no simulator process under statrack fly"
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    while True:  # the rest of what it said
        try:
            seen.append(lines.get(timeout=2.0))
        except queue.Empty:
            break
    text = "".join(seen)
    assert code == 128 + signal.SIGTERM, text[-3000:]
    assert "statrack fly: terminated" in text
    assert "mission end: hold (interrupted)" in text, text[-3000:]
    end = time.monotonic() + 10.0
    while any(_alive(pid) for pid in simulators) and time.monotonic() < end:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in simulators), "the simulator outlived statrack fly"
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["end_state"] == "interrupted in follow (Hold)", report["end_state"]
    assert report["mission_time_s"] > 0 and report["simulated"]
    assert any(e.get("kind") == "interrupted" for e in report["safety_events"]), report["safety_events"]
    assert "Traceback" not in text, text[-3000:]
