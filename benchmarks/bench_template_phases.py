"""Does a look-alike take the track over? Every template-update phase, replayed offline.

    python benchmarks/bench_template_phases.py FLIGHT.mcap [--start 70] [--end 85] [--min-iou 0,0.5]
        [--postprocess damped] [--filter box_gate_mahalanobis=5 ...]

The demo mission's look-alike passes the target twice (40 s and about 73 s); at the second pass
the tracker answers frames on it, confidently (single ones or a few in a row). Slot 2 of the template list is
refreshed every `update_interval` (25) frames, so whether one of those frames becomes a template
depends on where the 25-frame cycle stands, which thread timing decides run to run. This script
reruns the recorded frames through the shipped tracker and the mission's own box filter and
search guidance (as `statrack replay --tracker demo` does; the filters with today's defaults,
whatever the recording flew), takes a snapshot at --start, and from it replays --start..--end
once per phase of the update cycle, for each `update_min_iou` given
(0 is the paper's rule: any confident box becomes the template; 0.5 the default). It prints,
per phase, the IoU with the target and with the look-alike over the last 20 frames and how many
look-alike boxes the box filter accepted; then, per setting, how many phases of the cycle end off
the target (on the look-alike, or on nothing once the camera has followed the look-alike away
from the recorded frames). `--filter KEY=VALUE` changes one box/ground filter setting from its
default, to compare filter settings on the same phases.

Needs a recording with frames (`statrack fly --sim --scenario demo --record F.mcap`); the frames
are JPEG, so the tracker sees what the flight saw up to compression.
"""

from __future__ import annotations

import argparse
import copy
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.filter import FilterConfig  # noqa: E402
from companion.pipeline import Pose  # noqa: E402
from companion.recording_reader import read_recording  # noqa: E402
from companion.replay import build_pipeline  # noqa: E402
from companion.topics import INIT, MEASUREMENT, TICK  # noqa: E402
from tracker.base import iou  # noqa: E402
from tracker.factory import create_tracker  # noqa: E402
from tracker.paths import DEFAULT_POSTPROCESS, POSTPROCESS  # noqa: E402
from tracker.runtime import RuntimeConfig, runtime_for_path  # noqa: E402

# SpikingTracker's per-video state: what a snapshot must restore (the network is shared)
_STATE = ("_box", "_template1", "_template2", "_frame_index", "_frame_shape")


def _copied(value):
    return value.clone() if hasattr(value, "clone") else copy.copy(value)  # tensors, arrays, tuples, ints


def _snapshot(tracker) -> dict:
    return {name: _copied(getattr(tracker, name)) for name in _STATE}


def _restore(tracker, state: dict) -> None:
    for name, value in state.items():
        setattr(tracker, name, _copied(value))


def _step(rec, tracker, pipeline, ev, t0: float):
    """One recorded frame through tracker + pipeline, as the mission runs it."""
    index, t = int(ev["frame_index"]), float(ev["capture_time"])
    if ev["topic"] == INIT:  # the box reaches the filters as the next, initial measurement
        tracker.init(rec.image(index), tuple(ev["box"]))
        return None
    pose = Pose.from_dict(ev["pose"])
    if ev["initial"]:
        pipeline.measure(t, tuple(ev["box"]), 1.0, pose)
        return None
    image = rec.image(index)
    if image is None:
        return None
    hint = pipeline.search_box(t)
    out = tracker.update(image) if hint is None else tracker.update_near(image, hint)
    outcome = pipeline.measure(t, tuple(out.box) if out.valid else None, out.score, pose, found=out.found)
    truth = rec.truth.get(index) or {}
    lookalikes = [d for d in (truth.get("distractor_boxes") or []) if d]
    on_target = iou(out.box, truth["box"]) if truth.get("box") else 0.0
    on_lookalike = max([iou(out.box, d) for d in lookalikes] or [0.0])
    return t - t0, on_target, on_lookalike, outcome.accepted


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recording")
    parser.add_argument("--start", type=float, default=70.0, help="snapshot time, s after the first setpoint")
    parser.add_argument("--end", type=float, default=85.0)
    parser.add_argument("--min-iou", default="0,0.5", help="update_min_iou settings to compare, comma-separated")
    parser.add_argument("--phases", help="comma-separated phases to replay (default: the whole cycle)")
    parser.add_argument("--postprocess", default=DEFAULT_POSTPROCESS, choices=sorted(POSTPROCESS),
                        help=f"box post-processing preset (default {DEFAULT_POSTPROCESS}, as statrack fly and eval)")
    parser.add_argument("--filter", action="append", default=[], metavar="KEY=VALUE",
                        help="a FilterConfig setting to change from its default (repeatable)")
    args = parser.parse_args(argv)
    try:
        filter_cfg = asdict(FilterConfig().with_overrides(args.filter))
    except ValueError as exc:
        parser.error(str(exc))
    try:
        settings = [float(v) for v in args.min_iou.split(",")]
    except ValueError:
        parser.error(f"--min-iou takes numbers like 0,0.5, got {args.min_iou!r}")
    rec = read_recording(args.recording)
    ticks = rec.of(TICK)
    if not ticks or not rec.images:
        parser.error(f"{args.recording}: needs pipeline events and frames (record without --record-format none)")
    t0 = float(ticks[0]["now"])
    frames = [e for e in rec.events if e["topic"] in (INIT, MEASUREMENT)]
    before = [e for e in frames if float(e["capture_time"]) - t0 < args.start]
    window = [e for e in frames if e["topic"] == MEASUREMENT and not e["initial"]
              and args.start <= float(e["capture_time"]) - t0 < args.end]
    # the flight's camera, controller and governor; the box and ground filters as they are now (or --filter)
    config_now = {**rec.config, "mission": {**rec.config["mission"], "filter": filter_cfg}}
    cycle = RuntimeConfig().update_interval
    phases = [int(v) for v in args.phases.split(",")] if args.phases else list(range(cycle))
    summary = {}
    for min_iou in settings:
        runtime = runtime_for_path("auto", RuntimeConfig(**POSTPROCESS[args.postprocess], update_min_iou=min_iou))
        tracker = create_tracker("demo", None, runtime)
        pipeline = build_pipeline(config_now)
        for ev in before:
            _step(rec, tracker, pipeline, ev, t0)
        state = _snapshot(tracker)
        lost = 0
        print(f"update_min_iou {min_iou}: snapshot at {args.start:.1f} s "
              f"(frame {state['_frame_index']}), replaying to {args.end:.1f} s for {len(phases)} of the {cycle} phases",
              flush=True)
        for phase in phases:
            _restore(tracker, state)
            tracker._frame_index = state["_frame_index"] + phase
            branch = copy.deepcopy(pipeline)  # filters as they stood at the snapshot
            rows = np.array([r for r in (_step(rec, tracker, branch, ev, t0) for ev in window) if r is not None])
            last = rows[-20:]
            accepted_lookalike = int(((rows[:, 2] > 0.3) & (rows[:, 3] > 0)).sum())
            ended_off_target = last[:, 1].mean() < 0.3
            lost += ended_off_target
            print(f"  phase {phase:2d}: last 20 frames IoU target {last[:, 1].mean():.2f}, look-alike "
                  f"{last[:, 2].mean():.2f}; look-alike boxes accepted {accepted_lookalike:3d}"
                  f"{'  <- track taken over' if ended_off_target else ''}", flush=True)
        summary[min_iou] = lost
    print()
    for min_iou, lost in summary.items():
        print(f"update_min_iou {min_iou}: {lost} of {len(phases)} update "
              f"phases end off the target ({100.0 * lost / len(phases):.0f}%)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
