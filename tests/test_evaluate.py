"""End to end: two trackers on a generated OTB-layout benchmark, in parallel processes; report,
tables and plots written and consistent; an interrupted run resumes."""

import csv
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from training.datasets.synthetic import make_clip


@pytest.fixture
def otb_benchmark(tmp_path):
    root = tmp_path / "bench"
    for k, seed in enumerate((11, 12, 13)):
        clip = make_clip(seed, frames=12, distractor=False)
        folder = root / f"Seq{k}" / "img"
        folder.mkdir(parents=True)
        for i, frame in enumerate(clip.frames):
            cv2.imwrite(str(folder / f"{i + 1:04d}.jpg"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        rows = [",".join(f"{v + (1 if j < 2 else 0):.2f}" for j, v in enumerate(b)) for b in clip.boxes]  # 1-based
        rows[5] = "0,0,0,0"  # an absent frame
        (root / f"Seq{k}" / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    return root


def _eval(root, out, *extra):
    return subprocess.run([sys.executable, "-m", "companion.cli", "eval", "--dataset", "otb", "--root", str(root),
                           "--tracker", "opencv-mil", "--tracker", "statrack_tiny", "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_two_trackers_report_tables_and_plots_agree(otb_benchmark, tmp_path):
    out = tmp_path / "eval"
    proc = _eval(otb_benchmark, out, "--workers", "2", "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert report == json.loads((out / "report.json").read_text())
    assert set(report["trackers"]) == {"opencv-mil", "statrack_tiny"}
    for name, t in report["trackers"].items():
        assert set(t["sequences"]) == {"Seq0", "Seq1", "Seq2"}
        assert t["auc"] == pytest.approx(np.mean([s["auc"] for s in t["sequences"].values()]))
        assert all(s["frames_scored"] == 11 for s in t["sequences"].values())  # the absent frame excluded
        assert 0 <= t["auc"] <= 1 and t["fps"] > 0
        lines = (out / "results" / name / "Seq0.txt").read_text().splitlines()
        assert len(lines) == 12 and len(lines[0].split(",")) == 4
    assert report["trackers"]["statrack_tiny"]["energy_mj"] > 0
    assert report["trackers"]["opencv-mil"]["auc"] > 0.3  # MIL follows these easy clips
    with open(out / "table.csv") as fh:
        rows = {r["tracker"]: r for r in csv.DictReader(fh)}
    for name, t in report["trackers"].items():
        assert float(rows[name]["succ"]) == pytest.approx(100 * t["auc"], abs=0.051)
        assert float(rows[name]["prec"]) == pytest.approx(100 * t["precision"], abs=0.051)
    assert "| opencv-mil |" in (out / "table.md").read_text()
    with open(out / "sequences.csv") as fh:
        per_seq = list(csv.DictReader(fh))
    assert len(per_seq) == 6
    for r in per_seq:
        s = report["trackers"][r["tracker"]]["sequences"][r["sequence"]]
        assert float(r["prec"]) == pytest.approx(100 * s["precision"], abs=0.051)
    assert (out / "plots" / "overall.png").stat().st_size > 10_000


def test_interrupted_run_resumes_only_what_is_missing(otb_benchmark, tmp_path):
    out = tmp_path / "eval"
    assert _eval(otb_benchmark, out, "--sequences", "Seq0,Seq1").returncode == 0
    done = out / "results" / "opencv-mil" / "Seq0.json"
    stamp = done.stat().st_mtime_ns
    (out / "results" / "statrack_tiny" / "Seq1.json").unlink()  # as if killed before finishing Seq1
    proc = _eval(otb_benchmark, out, "--sequences", "Seq0,Seq1")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert done.stat().st_mtime_ns == stamp
    assert (out / "results" / "statrack_tiny" / "Seq1.json").exists()


def test_bad_benchmark_root_is_a_clear_error(tmp_path):
    proc = _eval(tmp_path / "missing", tmp_path / "out")
    assert proc.returncode == 2 and "OTB-layout root" in proc.stderr and "Traceback" not in proc.stderr


def test_rerun_with_other_weights_under_the_same_label_is_refused(otb_benchmark, tmp_path):
    import torch

    from tracker.checkpoint import save_checkpoint
    from tracker.model import build_model

    paths = []
    for seed in (1, 2):  # two different models, both files named model.pt: one label, "model"
        torch.manual_seed(seed)
        paths.append(save_checkpoint(tmp_path / f"run{seed}" / "model.pt", build_model("statrack_tiny"), {"seed": seed}))
    out = tmp_path / "eval"

    def run(checkpoint):
        return subprocess.run([sys.executable, "-m", "companion.cli", "eval", "--dataset", "otb", "--root",
                               str(otb_benchmark), "--sequences", "Seq0", "--tracker", "statrack_tiny",
                               "--checkpoint", str(checkpoint), "--out", str(out)],
                              capture_output=True, text=True, timeout=600)

    assert run(paths[0]).returncode == 0
    record = out / "results" / "model" / "Seq0.json"
    first = record.read_text()
    assert json.loads(first)["fingerprint"]["weights_sha256"]
    same = run(paths[0])
    assert same.returncode == 0 and record.read_text() == first  # the same weights resume: nothing redone
    other = run(paths[1])
    assert other.returncode == 2 and "made by another 'model' tracker" in other.stderr
    assert "Traceback" not in other.stderr and record.read_text() == first
