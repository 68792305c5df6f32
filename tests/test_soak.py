"""The soak test's parts: the resource sampler (on the mission clock, reading /proc), the pass
rule, and a short lockstep flight sampled every 30 simulated seconds that must end with the
threads and descriptors it had once it was settled (benchmarks/bench_soak.py flies the hour)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from companion.observers import ObserverGroup
from companion.resource_sampler import ProcessUsage, ResourceSampler, process_usage
from companion.soak import SoakRule, bytes_per_hour, judge
from companion.truth_score import TruthScore

LINUX = Path("/proc/self/status").is_file()


def _sample(t: float, rss: float = 300.0, threads: int = 7, fds: int = 9, size: int | None = None) -> dict:
    return {"t": t, "rss_mb": rss, "threads": threads, "fds": fds, "file_bytes": size, "others_rss_mb": {}}


def test_samples_follow_the_mission_clock_not_the_tick_count():
    reads = []

    def read(proc: Path) -> ProcessUsage:
        reads.append(proc)
        return ProcessUsage(100.0 + len(reads), 5, 6)

    sampler = ResourceSampler(30.0, read=read, size=lambda _: 1234)
    for k in range(0, 1201):  # 60 s of 20 Hz ticks from t = 1000 s
        sampler.tick(1000.0 + 0.05 * k, (0.0, 0.0, -15.0))
    assert [s.t for s in sampler.samples] == [0.0, 30.0, 60.0]
    sampler.tick(1100.0, (0.0, 0.0, -15.0))  # a stall: one sample when time comes back, none to catch up
    sampler.tick(1100.05, (0.0, 0.0, -15.0))
    assert [s.t for s in sampler.samples] == [0.0, 30.0, 60.0, 100.0]
    assert len(reads) == 4 and sampler.samples[-1].file_bytes == 1234
    report = sampler.report()["resources"]
    assert report["interval_s"] == 30.0 and report["samples"][1]["rss_mb"] == 102.0


@pytest.mark.skipif(not LINUX, reason="reads /proc")
def test_process_usage_sees_a_new_descriptor_and_a_new_thread(tmp_path):
    before = process_usage()
    assert before.rss_mb > 10 and before.threads >= 1 and before.fds >= 3
    with open(tmp_path / "held", "w"):
        assert process_usage().fds == before.fds + 1
    release = threading.Event()
    worker = threading.Thread(target=release.wait, daemon=True)
    worker.start()
    try:
        assert process_usage().threads == before.threads + 1
    finally:
        release.set()
        worker.join(timeout=10)
    grown = bytearray(64 << 20)  # 64 MB touched: the resident set shows it
    grown[::4096] = b"x" * len(grown[::4096])
    assert process_usage().rss_mb > before.rss_mb + 50
    del grown


def test_the_rule_passes_flat_samples_and_fails_growth_and_leaks():
    flat = [_sample(60.0 * m, rss=300.0 + 0.1 * m) for m in range(61)]
    assert judge(flat)["passed"]
    grown = [_sample(60.0 * m, rss=300.0 + (20.0 if m == 60 else 0.0)) for m in range(61)]  # +6.7%
    assert not judge(grown)["passed"] and judge(grown)["checks"]["rss"]["growth"] == pytest.approx(20 / 300)
    leaked = [_sample(60.0 * m, fds=9 + (m >= 30)) for m in range(61)]
    verdict = judge(leaked)
    assert not verdict["passed"] and "fds" in verdict["why"] and verdict["checks"]["threads"]["passed"]
    assert judge(leaked, SoakRule(fd_slack=1))["passed"]
    short = flat[:40]  # the flight ended at minute 39: nothing is proven
    assert not judge(short)["passed"] and "ended before" in judge(short)["why"]
    sized = [_sample(60.0 * m, size=1_000_000 * m) for m in range(11)]
    assert bytes_per_hour(sized) == pytest.approx(60e6)


def test_the_group_hands_on_everything_and_merges_reports():
    score, sampler = TruthScore(15.0, 15.0), ResourceSampler(1.0, read=lambda _: ProcessUsage(1.0, 1, 1))
    group = ObserverGroup(score, None, sampler)
    group.tick(0.0, (0.0, 0.0, -15.0))
    report = group.report()
    assert set(report) == set(TruthScore.empty_report()) | {"resources"}
    assert len(report["resources"]["samples"]) == 1
    with pytest.raises(ValueError, match="two flight observers"):
        ObserverGroup(score, score).report()


@pytest.mark.slow
@pytest.mark.skipif(not LINUX, reason="reads /proc")
def test_a_short_lockstep_flight_leaks_no_thread_or_descriptor(tmp_path):
    """3 simulated minutes of follow with the truth tracker, sampled every 30 s: the sampler
    works inside a real flight and, from the first 30 s on, threads and descriptors stay put."""
    report_path = tmp_path / "report.json"
    cmd = [sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "fly", "--sim", "--lockstep",
           "--scenario", "demo", "--seed", "0", "--tracker", "truth", "--threads", "1", "--seconds", "181",
           "--quiet", "--no-record", "--sample-resources", "30", "--report", str(report_path)]
    start = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    report = json.loads(report_path.read_text())
    samples = report["resources"]["samples"]
    assert [s["t"] for s in samples] == [30.0 * k for k in range(7)]
    assert all(s["rss_mb"] > 50 and s["threads"] >= 3 and s["fds"] >= 3 for s in samples)
    assert samples[0]["others_rss_mb"]["simulator"] > 20  # the simulator process is watched too
    verdict = judge(samples, SoakRule(settled_s=30.0, end_s=180.0))
    assert verdict["checks"]["threads"]["passed"] and verdict["checks"]["fds"]["passed"], verdict
    assert {s["threads"] for s in samples[1:]} == {samples[1]["threads"]}  # not even a passing one
    assert {s["fds"] for s in samples[1:]} == {samples[1]["fds"]}
    assert report["end_state"] == "hold" and time.monotonic() - start < 120
