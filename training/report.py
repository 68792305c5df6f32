"""Analysis of finished result files: metrics per tracker, per sequence and per attribute;
a table like the paper's Table 1 and one per sequence (Markdown and CSV); plots; the JSON report."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from .datasets.benchmarks import BenchmarkSequence
from .evaluate import read_results
from .metrics import AggregateScore, aggregate, score_sequence
from .plots import success_and_precision_plot


def _mean(values: list[float]) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def analyse(out: str | Path, benchmark: str, sequences: list[BenchmarkSequence], trackers: list[str],
            run: dict | None = None) -> dict:
    """Read every tracker's results, score them, write table.md, table.csv, sequences.md,
    sequences.csv, report.json and plots. `run`: how this run ran (torch threads, workers), kept
    in the report because the FPS figures depend on it; each sequence also keeps the thread
    count it was timed with, since a resumed run may have used another."""
    out = Path(out)
    report: dict = {"benchmark": benchmark, "sequences": len(sequences), "trackers": {}}
    if run is not None:
        report["run"] = run
    overall: dict[str, AggregateScore] = {}
    by_attribute: dict[str, dict[str, AggregateScore]] = {}
    attributes = sorted({a for seq in sequences for a, on in seq.attributes.items() if on})
    for name in trackers:
        scores, per_seq, fps, energy, rates = [], {}, [], [], []
        for seq in sequences:
            boxes, record = read_results(out, name, seq.name)
            score = score_sequence(boxes, seq.ground_truth)
            scores.append(score)
            per_seq[seq.name] = {**score.to_dict(), "fps": record["fps"],
                                 **{k: record[k] for k in ("energy_mj", "mean_firing_rate", "torch_threads")
                                    if k in record}}
            fps.append(record["fps"])
            energy.append(record.get("energy_mj"))
            rates.append(record.get("mean_firing_rate"))
        agg = aggregate(scores)
        overall[name] = agg
        entry = {"auc": agg.auc, "precision": agg.precision, "norm_precision": agg.norm_precision,
                 "fps": _mean(fps), "energy_mj": _mean(energy), "mean_firing_rate": _mean(rates),
                 "success_curve": agg.success_curve.tolist(), "precision_curve": agg.precision_curve.tolist(),
                 "sequences": per_seq, "attributes": {}}
        for attr in attributes:
            subset = [s for s, seq in zip(scores, sequences) if seq.attributes.get(attr)]
            a = aggregate(subset)
            by_attribute.setdefault(attr, {})[name] = a
            entry["attributes"][attr] = {"auc": a.auc, "precision": a.precision, "sequences": a.sequences}
        report["trackers"][name] = entry
    plots = [str(success_and_precision_plot(overall, benchmark, out / "plots" / "overall.png"))]
    for attr, scores in by_attribute.items():
        plots.append(str(success_and_precision_plot(scores, f"{benchmark} {attr}", out / "plots" / f"attr_{attr}.png")))
    report["plots"] = plots
    write_tables(report, out)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def _fmt(value: float, scale: float = 100.0, digits: int = 1) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value * scale:.{digits}f}"


def table_rows(report: dict) -> list[dict[str, str]]:
    rows = []
    for name, t in sorted(report["trackers"].items(), key=lambda kv: -kv[1]["auc"]):
        rows.append({"tracker": name, "prec": _fmt(t["precision"]), "succ": _fmt(t["auc"]),
                     "norm_prec": _fmt(t["norm_precision"]), "fps": _fmt(t["fps"], 1.0),
                     "energy_mj": _fmt(t["energy_mj"], 1.0, 3)})
    return rows


def write_tables(report: dict, out: Path) -> None:
    rows = table_rows(report)
    bench = report["benchmark"]
    lines = [f"| Tracker | {bench} Prec. | {bench} Succ. | Norm. Prec. | FPS | Energy (mJ) |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r['tracker']} | {r['prec']} | {r['succ']} | {r['norm_prec']} | {r['fps']} | {r['energy_mj']} |"
              for r in rows]
    (out / "table.md").write_text("\n".join(lines) + "\n")
    with open(out / "table.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["benchmark", "tracker", "prec", "succ", "norm_prec", "fps", "energy_mj"])
        writer.writeheader()
        for r in rows:
            writer.writerow({"benchmark": bench, **r})
    write_sequence_tables(report, out)


def write_sequence_tables(report: dict, out: Path) -> None:
    """sequences.md and sequences.csv: precision and success AUC per sequence and tracker. On a
    few short sequences the aggregate is decided by one or two of them, tracked or lost almost as
    a whole; this is where that shows."""
    trackers = [r["tracker"] for r in table_rows(report)]
    names = sorted({seq for t in report["trackers"].values() for seq in t["sequences"]})
    lines = ["| Sequence | " + " | ".join(f"{t} Prec. / Succ." for t in trackers) + " |",
             "|---|" + "---|" * len(trackers)]
    for seq in names:
        cells = []
        for t in trackers:
            s = report["trackers"][t]["sequences"].get(seq)
            cells.append("-" if s is None else f"{_fmt(s['precision'])} / {_fmt(s['auc'])}")
        lines.append(f"| {seq} | " + " | ".join(cells) + " |")
    (out / "sequences.md").write_text("\n".join(lines) + "\n")
    with open(out / "sequences.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["benchmark", "sequence", "tracker", "prec", "succ", "norm_prec",
                                                "frames_scored"])
        writer.writeheader()
        for seq in names:
            for t in trackers:
                s = report["trackers"][t]["sequences"].get(seq)
                if s is not None:
                    writer.writerow({"benchmark": report["benchmark"], "sequence": seq, "tracker": t,
                                     "prec": _fmt(s["precision"]), "succ": _fmt(s["auc"]),
                                     "norm_prec": _fmt(s["norm_precision"]), "frames_scored": s["frames_scored"]})
