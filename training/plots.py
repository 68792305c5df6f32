"""Success and precision plots (PNG, matplotlib), one curve per tracker, the score in the legend."""

from __future__ import annotations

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
