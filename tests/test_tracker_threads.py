"""The commands that run a tracker leave a core to the rest of the machine: their torch threads
default to the CPU count less one (tracker.threads), one rule for fly, eval, replay and bench.
On two loaded cores, two OpenMP threads beside the simulator and the recorder cut the mission's
frame rate tenfold, and `statrack eval` beside another busy process ran ten times slower with
two than with one (2026-12-17)."""

import json
import subprocess
import sys

import pytest

from companion.cli import build_parser
from companion.commands.threads import requested_threads
from tracker.threads import default_threads, threads_per_worker

COMMANDS = {
    "fly": ["fly", "--sim"],
    "eval": ["eval", "--dataset", "synthetic", "--tracker", "statrack_tiny", "--out", "unused"],
    "replay": ["replay", "/nonexistent/flight.mcap"],
    "bench": ["bench", "tracker"],
}


def statrack(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("cpus,threads", [(1, 1), (2, 1), (4, 3), (16, 15), (None, 1), (0, 1)])
def test_one_core_is_left_to_the_rest_of_the_machine(cpus, threads, monkeypatch):
    if cpus is None:  # os.cpu_count() may not know
        monkeypatch.setattr("os.cpu_count", lambda: None)
    assert default_threads(cpus) == threads


@pytest.mark.parametrize("threads,workers,share", [(1, 1, 1), (3, 1, 3), (3, 2, 1), (8, 2, 4), (2, 4, 1)])
def test_workers_share_the_thread_budget(threads, workers, share):
    assert threads_per_worker(threads, workers) == share


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_tracker_command_takes_threads_with_the_default_rule(command, monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 4)
    args = build_parser().parse_args(COMMANDS[command])
    assert args.threads is None and requested_threads(args) == 3
    args = build_parser().parse_args(COMMANDS[command] + ["--threads", "2"])
    assert requested_threads(args) == 2


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_zero_threads_is_one_clear_line_and_status_2(command):
    proc = statrack(*COMMANDS[command], "--threads", "0")
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [f"statrack {command}: error: --threads must be at least 1, got 0"]


def test_bench_reports_the_threads_it_ran_with():
    proc = statrack("bench", "tracker", "--models", "statrack_tiny", "--frames", "1", "--warmup", "0",
                    "--paths", "", "--threads", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["threads"] == 1


def test_eval_reports_the_threads_it_ran_with(tmp_path):
    proc = statrack("eval", "--dataset", "synthetic", "--seeds", "5000", "--frames", "3", "--tracker",
                    "statrack_tiny", "--out", str(tmp_path), "--threads", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["run"] == {"torch_threads": 1, "workers": 1, "threads_per_worker": 1}
    (sequence,) = report["trackers"]["statrack_tiny"]["sequences"].values()
    assert sequence["torch_threads"] == 1
