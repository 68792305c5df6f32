"""The mission scorecard: one row per seed from `statrack fly` reports, the aggregate a release is
judged by, and its table, JSON and plot.

A mission succeeds when the target was in view in at least 95% of frames, the flight did not
fail, was not taken over by an operator, and did not end returning or landing because of a
safety event (the geofence, the lost-target ladder's last step, a lost link); a return or landing
that is the mission's configured end action is no failure. The first loss is the first safety
event that means the follow broke down (target lost, geofence, takeover, link lost, an internal
error), with its time from the mission's start.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

SUCCESS_IN_VIEW = 0.95
SAFETY_ENDS = ("geofence", "target_lost_final", "link_lost")  # events that send the vehicle home or down
LOSS_KINDS = ("target_lost_stop", "target_lost_hold", "target_lost_final", "geofence", "takeover", "link_lost",
              "link_error", "internal_error")


@dataclass(frozen=True)
class MissionRow:
    seed: int
    in_view_pct: float | None
    distance_rms_m: float | None
    tracker_iou: float | None
    frames: int
    frames_not_found: int
    end_state: str
    first_loss_s: float | None
    first_loss_cause: str | None
    succeeded: bool


def row_from_report(seed: int, report: dict) -> MissionRow:
    in_view = report.get("in_view_fraction")
    end = str(report.get("end_state", "unknown"))
    loss = next((e for e in report.get("safety_events", []) if e.get("kind") in LOSS_KINDS), None)
    kinds = {e.get("kind") for e in report.get("safety_events", [])}
    failed = (end.startswith("failed") or "takeover" in kinds or end == "released to the operator"
              or (end in ("returning", "landing") and bool(kinds & set(SAFETY_ENDS))))
    return MissionRow(
        seed=seed,
        in_view_pct=None if in_view is None else round(100.0 * in_view, 2),
        distance_rms_m=_round(report.get("distance_error_m", {}).get("rms")),
        tracker_iou=_round(report.get("tracker_iou_mean"), 3),
        frames=int(report.get("frames", 0)),
        frames_not_found=int(report.get("frames_not_found", 0)),
        end_state=end,
        first_loss_s=None if loss is None else float(loss["t"]),
        first_loss_cause=None if loss is None else f"{loss['kind']}: {loss.get('detail', '')}".strip(),
        succeeded=bool(in_view is not None and in_view >= SUCCESS_IN_VIEW and not failed),
    )


def failed_row(seed: int, why: str) -> MissionRow:
    """A mission whose `statrack fly` did not produce a report."""
    return MissionRow(seed, None, None, None, 0, 0, f"failed: {why}", None, None, False)


def aggregate(rows: list[MissionRow]) -> dict:
    views = [r.in_view_pct for r in rows if r.in_view_pct is not None]
    rms = [r.distance_rms_m for r in rows if r.distance_rms_m is not None]
    return {
        "missions": len(rows),
        "succeeded": sum(r.succeeded for r in rows),
        "failed_seeds": [r.seed for r in rows if not r.succeeded],
        "in_view_mean": round(sum(views) / len(views), 2) if views else None,
        "in_view_min": min(views) if views else None,
        "distance_rms_median_m": _median(rms),
    }


def write_outputs(out: Path, rows: list[MissionRow], settings: dict) -> dict:
    """scorecard.json, scorecard.csv, scorecard.md and scorecard.png under `out`; returns the JSON."""
    out.mkdir(parents=True, exist_ok=True)
    report = {"settings": settings, "aggregate": aggregate(rows), "missions": [asdict(r) for r in rows]}
    (out / "scorecard.json").write_text(json.dumps(report, indent=2) + "\n")
    with open(out / "scorecard.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(asdict(rows[0]).keys()) if rows else ["seed"])
        writer.writeheader()
        for r in rows:
            writer.writerow(asdict(r))
    (out / "scorecard.md").write_text(markdown_table(rows, report["aggregate"]))
    plot(rows, out / "scorecard.png", title=settings.get("title", "mission scorecard"))
    return report


def markdown_table(rows: list[MissionRow], agg: dict) -> str:
    lines = ["| seed | in view | distance RMS | tracker IoU | frames not found | end state | first loss |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        loss = "-" if r.first_loss_s is None else f"{r.first_loss_s:.1f} s {r.first_loss_cause}"
        mark = "" if r.succeeded else " **x**"
        lines.append(f"| {r.seed}{mark} | {_fmt(r.in_view_pct, '%')} | {_fmt(r.distance_rms_m, ' m')} | "
                     f"{_fmt(r.tracker_iou)} | {r.frames_not_found} / {r.frames} | {r.end_state} | {loss} |")
    lines.append("")
    lines.append(f"{agg['succeeded']} of {agg['missions']} succeeded (in view >= {100 * SUCCESS_IN_VIEW:.0f}% and "
                 f"no safety return or landing); in view mean {_fmt(agg['in_view_mean'], '%')}, "
                 f"min {_fmt(agg['in_view_min'], '%')}; distance RMS median {_fmt(agg['distance_rms_median_m'], ' m')}")
    return "\n".join(lines) + "\n"


def plot(rows: list[MissionRow], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = list(range(len(rows)))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(max(6.0, 0.4 * len(rows) + 2), 5.5), sharex=True)
    colours = ["tab:green" if r.succeeded else "tab:red" for r in rows]
    top.bar(x, [r.in_view_pct or 0.0 for r in rows], color=colours)
    top.axhline(100 * SUCCESS_IN_VIEW, color="grey", linestyle="--", linewidth=1)
    top.set_ylabel("target in view (%)")
    top.set_ylim(0, 102)
    top.set_title(title)
    bottom.bar(x, [r.distance_rms_m if r.distance_rms_m is not None and r.distance_rms_m < 50 else 50.0
                       for r in rows], color=colours)
    bottom.set_ylabel("distance error RMS (m, cut at 50)")
    bottom.set_xticks(x, [str(r.seed) for r in rows])
    bottom.set_xlabel("seed (red: failed)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _round(v, digits: int = 3):
    return None if v is None or not math.isfinite(v) else round(float(v), digits)


def _median(values: list[float]) -> float | None:
    if not values:
        return None
    s = sorted(values)
    mid = len(s) // 2
    return round(s[mid] if len(s) % 2 else (s[mid - 1] + s[mid]) / 2, 3)


def _fmt(v, unit: str = "") -> str:
    return "-" if v is None else f"{v:.2f}{unit}" if unit != "%" else f"{v:.1f}%"
