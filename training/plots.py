"""Plots (PNG, matplotlib): success and precision curves per tracker, and a training run's curves."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .metrics import CENTRE_THRESHOLDS, IOU_THRESHOLDS, AggregateScore  # noqa: E402


def success_and_precision_plot(scores: dict[str, AggregateScore], title: str, path: Path) -> Path:
    fig, (ax_s, ax_p) = plt.subplots(1, 2, figsize=(11, 4.5))
    ranked = sorted(scores.items(), key=lambda kv: -kv[1].auc)
    for name, score in ranked:
        ax_s.plot(IOU_THRESHOLDS, score.success_curve, label=f"{name} [{score.auc:.3f}]", linewidth=2)
    for name, score in sorted(scores.items(), key=lambda kv: -kv[1].precision):
        ax_p.plot(CENTRE_THRESHOLDS, score.precision_curve, label=f"{name} [{score.precision:.3f}]", linewidth=2)
    sequences = max((s.sequences for s in scores.values()), default=0)
    ax_s.set(title=f"Success plot of OPE - {title} ({sequences} seq.)", xlabel="Overlap threshold",
             ylabel="Success rate", xlim=(0, 1), ylim=(0, 1.02))
    ax_p.set(title=f"Precision plot of OPE - {title}", xlabel="Location error threshold (px)",
             ylabel="Precision", xlim=(0, 50), ylim=(0, 1.02))
    ax_p.axvline(20, color="grey", linestyle=":", linewidth=1)
    for ax in (ax_s, ax_p):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower left" if ax is ax_s else "lower right", fontsize=8, title="AUC" if ax is ax_s else "@20px")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def read_csv_rows(path: Path) -> list[dict[str, float]]:
    """A numeric CSV (metrics.csv, validation.csv) as one dict per row; empty cells are left out."""
    with open(path, newline="") as fh:
        return [{k: float(v) for k, v in row.items() if v not in ("", None)} for row in csv.DictReader(fh)]


def training_curves_figure(metrics: list[dict[str, float]], validation: list[dict[str, float]]):
    """Losses, training IoU and the MI weight by step, and the held-out AUC / precision when the
    run validated: the figure one looks at to decide whether more steps would pay."""
    panels = 3 if validation else 2
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 4.2))
    steps = [row["step"] for row in metrics]
    ax_loss, ax_fit = axes[0], axes[1]
    for key in ("loss", "focal", "giou", "l1"):
        ax_loss.plot(steps, [row[key] for row in metrics], label=key, linewidth=1.2)
    ax_loss.set(title="Training losses", xlabel="step", yscale="log")
    ax_fit.plot(steps, [row["iou"] for row in metrics], label="IoU on training crops", linewidth=1.2)
    ax_fit.plot(steps, [row["lambda_mi"] for row in metrics], label="AMIM weight", linewidth=1.2)
    ax_fit.set(title="Fit", xlabel="step", ylim=(0, 1))
    if validation:
        ax_val = axes[2]
        val_steps = [row["step"] for row in validation]
        for key, label in (("auc", "success AUC"), ("precision", "precision @20px")):
            ax_val.plot(val_steps, [row[key] for row in validation], marker="o", label=label, linewidth=1.5)
        ax_val.set(title=f"Validation ({int(validation[-1]['sequences'])} held-out sequences)", xlabel="step",
                   ylim=(0, 1))
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def training_curves_plot(metrics_csv: Path, validation_csv: Path | None, path: Path) -> Path:
    """`training_curves_figure` from a run's metrics.csv (and validation.csv where there is one)."""
    metrics = read_csv_rows(metrics_csv)
    if not metrics:
        raise ValueError(f"{metrics_csv} has no rows to plot")
    validation = read_csv_rows(validation_csv) if validation_csv is not None and validation_csv.exists() else []
    fig = training_curves_figure(metrics, validation)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
