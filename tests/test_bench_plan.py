"""`statrack bench tracker` by default times what a user picks between (the reference and the
exact fast paths of statrack and statrack_s, integer mode) in a few minutes, says beforehand
about how long it will take, and counts its progress in the network passes it really makes."""

import json
import subprocess
import sys

import pytest

import tracker.bench as bench
from companion.cli import build_parser
from companion.commands.bench import bench_selection
from tracker.bench_plan import (DEFAULT_PATHS, FAST_PATHS, MODES, BenchRun, estimate_seconds, parse_choice_list,
                                plan_runs, run_passes, total_passes)
from tracker.paths import EXACT_PATHS, PATHS


def _selection(*argv):
    return bench_selection(build_parser().parse_args(["bench", "tracker", *argv]))


def test_the_default_is_the_reference_and_the_exact_int8_path_of_both_models():
    models, modes, paths = _selection()
    assert models == ["statrack", "statrack_s"] and modes == ("integer",) and paths == ("int8",)
    assert set(DEFAULT_PATHS) <= set(EXACT_PATHS)
    runs = plan_runs(models, modes, paths)
    assert [(r.model, r.mode, r.path) for r in runs] == [
        ("statrack", "integer", "reference"), ("statrack", "integer", "int8"),
        ("statrack_s", "integer", "reference"), ("statrack_s", "integer", "int8")]


def test_all_expands_to_every_path_and_mode():
    _, modes, paths = _selection("--paths", "all", "--modes", "all")
    assert paths == FAST_PATHS == tuple(p for p in PATHS if p != "reference")
    assert modes == MODES == ("integer", "spikes")
    assert _selection("--paths", "")[2] == ()
    assert _selection("--paths", "fast-fp32, int8")[2] == ("fast-fp32", "int8")


def test_unknown_words_are_named():
    with pytest.raises(ValueError, match="unknown path: turbo"):
        parse_choice_list("int8,turbo", DEFAULT_PATHS, FAST_PATHS, "path")


def test_fast_paths_need_the_integer_reference():
    assert plan_runs(["statrack_tiny"], ("spikes",), ("int8",)) == [BenchRun("statrack_tiny", "spikes", "reference")]


def test_the_estimate_scales_with_the_measured_reference_and_the_work():
    runs = plan_runs(["a"], ("integer",), ())
    one = estimate_seconds(runs, {"a": 1.0}, frames=30, warmup=5, modes=("integer",), native_bf16=True)
    assert one == pytest.approx(run_passes(runs[0], 30, 5) + 1)  # the runs' passes and the firing-rate pass
    assert estimate_seconds(runs, {"a": 2.0}, 30, 5, ("integer",), True) == pytest.approx(2 * one)
    full = plan_runs(["a"], MODES, FAST_PATHS)
    slow = estimate_seconds(full, {"a": 1.0}, 30, 5, MODES, native_bf16=False)
    assert slow > estimate_seconds(full, {"a": 1.0}, 30, 5, MODES, native_bf16=True) > 10 * one


class _CountingBar:
    """Stands in for tqdm: records the bar's length and what was counted."""

    last = None

    def __init__(self, total, **_):
        self.total, self.n = total, 0
        _CountingBar.last = self

    def update(self, n=1):
        self.n += n

    def set_description(self, _):
        pass

    def write(self, _):
        pass

    def close(self):
        pass


def test_the_progress_bar_counts_every_network_pass(monkeypatch):
    calls = {"n": 0}
    network = bench.SpikingTracker.network

    def counted(self, *crops):
        calls["n"] += 1
        return network(self, *crops)

    monkeypatch.setattr(bench, "tqdm", _CountingBar)
    monkeypatch.setattr(bench.SpikingTracker, "network", counted)
    settings = bench.BenchSettings(frames=2, warmup=1, frame_width=320, frame_height=240)
    report = bench.run_benchmark(["statrack_tiny"], settings, ("integer",), progress=True, fast_paths=("int8",))
    probe_passes = 3  # the estimate's timing of the reference
    runs = plan_runs(["statrack_tiny"], ("integer",), ("int8",))
    assert _CountingBar.last.total == total_passes(runs, 2, 1) + 1
    assert calls["n"] - probe_passes == total_passes(runs, 2, 1)  # the firing-rate pass calls the model directly
    assert _CountingBar.last.n == _CountingBar.last.total
    assert report["estimate_s"] > 0 and report["wall_s"] > 0
    assert report["models"]["statrack_tiny"]["paths"]["int8"]["max_score_diff_vs_reference"] == 0.0


def test_the_estimate_is_printed_before_the_first_run_and_the_table_after():
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "bench", "tracker",
                           "--models", "statrack_tiny", "--frames", "2", "--warmup", "1", "--threads", "1"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "estimated time: about" in out and "an estimate" in out
    assert out.index("estimated time") < out.index("statrack_tiny integer")
    table = out[out.index("model "):]
    assert "reference integer" in table and "int8" in table and "yes" in table
    assert "took " in out and "(estimated " in out
    assert "1 torch thread" in out


def test_json_reports_what_was_timed():
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "bench", "tracker", "--models", "statrack_tiny",
                           "--frames", "1", "--warmup", "0", "--paths", "", "--threads", "1", "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["modes"] == ["integer"] and report["paths"] == ["reference"] and report["threads"] == 1
    assert set(report["models"]["statrack_tiny"]) >= {"integer", "best", "mean_firing_rate"}
    assert report["models"]["statrack_tiny"]["max_abs_diff_integer_vs_spikes"] is None
