"""The mission scorecard: the success rule on reports, and `statrack missions` end to end (real
lockstep flights with the simulator's true box, two seeds)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from companion.scorecard import aggregate, failed_row, row_from_report


def _report(in_view: float, end_state: str = "hold", events=()) -> dict:
    return {"in_view_fraction": in_view, "end_state": end_state, "distance_error_m": {"rms": 1.234567},
            "tracker_iou_mean": 0.81234, "frames": 100, "frames_not_found": 3, "safety_events": list(events)}


def test_success_needs_the_target_in_view_and_no_safety_return():
    assert row_from_report(0, _report(0.95)).succeeded
    assert not row_from_report(1, _report(0.949)).succeeded
    lost = [{"t": 90.0, "kind": "target_lost_final", "detail": "target lost for 12 s: return"}]
    fence = [{"t": 80.0, "kind": "geofence", "detail": "outside the fence"}]
    assert not row_from_report(2, _report(1.0, "returning", lost)).succeeded
    assert not row_from_report(3, _report(1.0, "landing", fence)).succeeded
    assert row_from_report(8, _report(1.0, "returning")).succeeded  # --end return, as configured
    assert not row_from_report(9, _report(1.0, "released to the operator",
                                          [{"t": 50.0, "kind": "takeover", "detail": "mode changed"}])).succeeded
    assert not row_from_report(4, _report(1.0, "failed in takeoff: refused")).succeeded
    assert not failed_row(5, "no report").succeeded


def test_the_first_loss_is_the_first_event_that_breaks_the_follow():
    events = [{"t": 0.7, "kind": "stale", "detail": "no vision result"},
              {"t": 48.2, "kind": "target_lost_stop", "detail": "target lost: stopping"},
              {"t": 60.0, "kind": "geofence", "detail": "outside the fence"}]
    row = row_from_report(7, _report(0.6, "returning", events))
    assert row.first_loss_s == 48.2 and row.first_loss_cause.startswith("target_lost_stop")
    assert row.distance_rms_m == 1.235 and row.in_view_pct == 60.0


def test_the_aggregate_counts_and_names_the_failures():
    rows = [row_from_report(0, _report(1.0)), row_from_report(1, _report(0.5, "hold")),
            row_from_report(2, _report(0.97))]
    agg = aggregate(rows)
    assert agg["missions"] == 3 and agg["succeeded"] == 2 and agg["failed_seeds"] == [1]
    assert agg["in_view_min"] == 50.0 and agg["in_view_mean"] == pytest.approx(82.33, abs=0.01)


@pytest.mark.slow
def test_statrack_missions_flies_each_seed_and_writes_the_scorecard(tmp_path):
    out = tmp_path / "missions"
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "missions", "--scenario", "random", "--seeds", "1-2",
                           "--tracker", "truth", "--seconds", "6", "--out", str(out), "--no-progress", "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "scorecard.json").read_text())
    assert report["aggregate"]["missions"] == 2
    assert [m["seed"] for m in report["missions"]] == [1, 2]
    for m in report["missions"]:
        assert m["frames"] == 6 * 20 + 1 and m["end_state"] == "hold", m
        flight = json.loads((out / f"seed_{m['seed']}" / "report.json").read_text())
        assert flight["lockstep"] and flight["seed"] == m["seed"]
    assert (out / "scorecard.png").stat().st_size > 1000
    assert "| seed | in view |" in (out / "scorecard.md").read_text()
    # --resume keeps the finished seeds (a lockstep mission is the same on a rerun) and flies the new one
    again = subprocess.run([sys.executable, "-m", "companion.cli", "missions", "--scenario", "random", "--seeds",
                            "1-3", "--tracker", "truth", "--seconds", "6", "--out", str(out), "--no-progress",
                            "--resume"], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stderr.count("kept the earlier lockstep mission's report") == 2, again.stderr[-3000:]
    resumed = json.loads((out / "scorecard.json").read_text())
    assert [m["seed"] for m in resumed["missions"]] == [1, 2, 3]
    assert resumed["missions"][:2] == report["missions"]
    # other settings (here the follow time) fly anew
    other = subprocess.run([sys.executable, "-m", "companion.cli", "missions", "--scenario", "random", "--seeds", "1",
                            "--tracker", "truth", "--seconds", "5", "--out", str(out), "--no-progress", "--resume"],
                           capture_output=True, text=True, timeout=600)
    assert other.returncode == 0 and "kept the earlier" not in other.stderr


def test_missions_refuses_bad_arguments(tmp_path):
    for args, message in ((["--seeds", "x"], "--seeds"), (["--workers", "0"], "--workers"),
                          (["--real-time", "--sim-latency-ms", "20"], "--sim-latency-ms needs lockstep")):
        proc = subprocess.run([sys.executable, "-m", "companion.cli", "missions", "--out", str(tmp_path / "m"),
                               *args], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and message in proc.stderr, (args, proc.stderr[-1000:])
