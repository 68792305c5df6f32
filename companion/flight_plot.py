"""The flight plot of a replayed (or just flown) run: one PNG with the top view of vehicle and
target paths, distance and height error over time, the tracker's score and IoU, the safety
events, and, when a .tlog is given, the autopilot's own telemetry beside the recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .replay import AnyRecording, ReplayResult, distance_errors


def write_flight_plot(recording: AnyRecording, result: ReplayResult, path: str | Path,
                      tlog: dict[str, np.ndarray] | None = None) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tracker.base import iou

    rows = 3 if tlog is not None else 2
    fig, axes = plt.subplots(rows, 2, figsize=(13, 4.2 * rows))
    t0 = recording.config.get("monotonic", result.ticks[0].t if result.ticks else 0.0)

    # top view
    ax = axes[0, 0]
    if result.ticks:
        pos = np.array([t.position_ned for t in result.ticks])
        ax.plot(pos[:, 1], pos[:, 0], color="tab:red", label="vehicle")
        ax.plot(pos[0, 1], pos[0, 0], "o", color="tab:red")
        est = np.array([t.target_estimate[:2] for t in result.ticks if t.target_estimate is not None])
        if len(est):
            ax.plot(est[:, 1], est[:, 0], color="tab:orange", lw=0.8, label="target (filter)")
    tgt = recording.truth_path()  # one more pass over a recording read lazily
    if len(tgt):
        ax.plot(tgt[:, 1], tgt[:, 0], color="tab:blue", label="target (truth)")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("top view")
    ax.axis("equal")
    ax.legend(loc="best", fontsize=8)

    # distance and height error
    ax = axes[0, 1]
    ts, dist, height = distance_errors(recording, result)
    if len(ts):
        ax.plot(ts - t0, dist, label="distance - standoff")
        ax.plot(ts - t0, height, label="height error")
    ax.axhline(0.0, color="grey", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("m")
    ax.set_title("follow error (needs simulator truth)" if not len(ts) else "follow error")
    ax.legend(loc="best", fontsize=8)

    # tracker score and IoU
    ax = axes[1, 0]
    ft = np.array([f.t - t0 for f in result.frames])
    if len(ft):
        ax.plot(ft, [f.score for f in result.frames], lw=0.8, label="score")
        ious = [(f.t - t0, iou(f.box, f.truth_box)) for f in result.frames if f.box is not None and f.truth_box]
        if ious:
            a = np.array(ious)
            ax.plot(a[:, 0], a[:, 1], lw=0.8, label="IoU vs truth")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("time (s)")
    ax.set_title("tracker")
    ax.legend(loc="best", fontsize=8)

    # setpoints (replayed and recorded) and safety events
    ax = axes[1, 1]
    if result.ticks:
        tt = np.array([t.t - t0 for t in result.ticks])
        sp = np.array([t.setpoint[:3] if t.setpoint is not None else [np.nan] * 3 for t in result.ticks])
        rec = np.array([t.recorded_setpoint[:3] if t.recorded_setpoint is not None else [np.nan] * 3
                        for t in result.ticks])
        for k, name in enumerate(("vN", "vE", "vD")):
            line, = ax.plot(tt, sp[:, k], lw=0.9, label=f"{name} replayed")
            ax.plot(tt, rec[:, k], lw=0.6, ls="--", color=line.get_color(), label=f"{name} recorded")
    for axis in (axes[0, 1], axes[1, 0], axes[1, 1]):
        for e in recording.safety:
            axis.axvline(e["t"] - t0, color="tab:red", lw=0.6, alpha=0.6)
    for e in recording.safety[:12]:
        axes[1, 1].annotate(e["kind"], (e["t"] - t0, 0), rotation=90, fontsize=6, color="tab:red",
                            xycoords=("data", "axes fraction"), va="bottom")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("m/s")
    ax.set_title("setpoints (red lines: safety events)")
    ax.legend(loc="best", fontsize=6, ncol=2)

    if tlog is not None:
        wall0 = recording.config.get("wall_time_ns", 0) * 1e-9
        tl = tlog["t"] - wall0
        ax = axes[2, 0]
        ax.plot(tl, tlog["alt"], label="altitude (tlog)")
        ax.plot(tl, tlog["speed"], label="ground speed (tlog)")
        for mt in tlog["mode_t"]:
            ax.axvline(mt - wall0, color="tab:purple", lw=0.6)
        ax.set_xlabel("time (s)")
        ax.set_title(f"autopilot telemetry ({int(tlog['messages'])} messages; purple: mode changes)")
        ax.legend(loc="best", fontsize=8)
        ax = axes[2, 1]
        ax.plot(tlog["east"], tlog["north"], label="vehicle (tlog)")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.axis("equal")
        ax.legend(loc="best", fontsize=8)

    fig.suptitle(f"{Path(recording.path).name}: {result.report.get('tracker')} "
                 f"(IoU {result.report.get('tracker_iou_mean') or float('nan'):.2f})")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return {"path": str(path)}
