"""`statrack replay`: run a recorded flight again through the same tracker, filter and controller,
and write a report, an overlay video and a flight plot."""

from __future__ import annotations

import argparse
import json

from tracker.paths import PATHS, POSTPROCESS

from .common import CommandError, emit_json
from .threads import add_threads_argument, requested_threads

# What a flight recorded before a runtime setting existed ran with: the settings a recording
# lacks are taken from here, not from today's defaults, so that it replays as it flew. Before
# size_lr and lost_score, OSTrack's box as is; before update_min_iou, the paper's template rule.
LEGACY_RUNTIME = {**POSTPROCESS["ostrack"], "update_min_iou": 0.0}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="replay a recorded flight (MCAP) through the tracker, filter and controller",
                       description="Feed a recording's inputs back through the follow pipeline and compare the "
                                   "setpoints with those that were sent. --tracker recorded (default) uses the "
                                   "recorded tracker outputs and must reproduce the setpoints exactly; truth uses "
                                   "the simulator's boxes; same reruns the flight's own tracker and checkpoint on "
                                   "the stored frames; any tracker spec reruns that one instead.")
    p.add_argument("recording", help="the .mcap file a `statrack fly` run wrote")
    p.add_argument("--tracker", default="recorded",
                   help="recorded | truth | same | statrack_demo | a checkpoint | opencv-mil ... (default recorded)")
    p.add_argument("--checkpoint", help="weights for a spiking tracker")
    p.add_argument("--path", choices=["auto", *PATHS],
                   help="compute path of a rerun spiking tracker (default: the flight's)")
    add_threads_argument(p, why="as statrack fly: a second thread waits on any other busy process's core")
    p.add_argument("--video", help="write the overlay video here (.mp4)")
    p.add_argument("--plot", help="write the flight plot here (.png)")
    p.add_argument("--tlog", help="a MAVLink .tlog of the same flight: its telemetry goes into the plot")
    p.add_argument("--report", help="write the replay report here (JSON)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def flown_runtime(recorded: dict | None) -> dict:
    """The RuntimeConfig fields a rerun uses: the flight's own, with LEGACY_RUNTIME for those it
    predates. A flight without a spiking tracker recorded none: a rerun gets today's defaults."""
    if not recorded:
        return {}
    return {**LEGACY_RUNTIME, **recorded}


def _tracker(args: argparse.Namespace, recording, threads: int):
    """RECORDED, TRUTH, or the tracker to rerun, built with `threads` torch threads."""
    from companion.replay import RECORDED, TRUTH
    from tracker.factory import create_tracker
    from tracker.runtime import RuntimeConfig, runtime_for_path
    from tracker.threads import set_torch_threads

    if args.tracker in (RECORDED, TRUTH):
        if args.checkpoint:
            raise CommandError(f"--checkpoint means nothing with --tracker {args.tracker}")
        return args.tracker
    flown = recording.config.get("tracker", {})
    spec, checkpoint = args.tracker, args.checkpoint
    if spec == "same":
        spec, checkpoint = flown.get("spec"), checkpoint or flown.get("checkpoint")
        if not spec or spec == "truth":
            raise CommandError(f"the flight's tracker ({spec}) cannot be rerun; use --tracker recorded or truth")
    runtime = flown_runtime(flown.get("runtime"))
    try:
        config = RuntimeConfig(**runtime)
        if args.path:
            config = runtime_for_path(args.path, config)
    except (TypeError, ValueError) as exc:
        raise CommandError(f"the flight's tracker settings {runtime} do not apply here ({exc}); choose --path") from None
    set_torch_threads(threads)
    return create_tracker(spec, checkpoint, config)


def run(args: argparse.Namespace) -> int:
    from companion.recording_stream import open_recording
    from companion.replay import replay

    if args.tlog and not args.plot:
        raise CommandError("--tlog goes into the flight plot: give --plot too")
    threads = requested_threads(args)  # checked first; torch gets it only if a tracker is rerun
    # read lazily, a chunk at a time: an hour's recording is gigabytes of frames; the video and
    # the plot read it once more each, and only they need the rows of every frame and tick
    recording = open_recording(args.recording)
    tracker = _tracker(args, recording, threads)
    result = replay(recording, tracker, progress=not args.no_progress, keep_rows=bool(args.video or args.plot))
    if recording.truncated:
        print(f"note: {args.recording} is incomplete; replayed up to its last complete chunk "
              f"({recording.truncated})")
    report = result.report
    report["torch_threads"] = threads if report["mode"] == "rerun" else None  # no network runs otherwise
    outputs = write_outputs(recording, result, args.video, args.plot, args.tlog, progress=not args.no_progress)
    report["outputs"] = outputs
    if args.report:
        emit_json(report, args.report, False)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        iou = report["tracker_iou_mean"]
        print(f"replayed {report['frames']} frames and {report['ticks']} setpoint ticks with {report['tracker']}: "
              f"setpoint max |diff| {report['setpoint_max_abs_diff']:.3g} "
              f"({'exact' if report['exact'] else 'differs'}), {report['setpoint_sent_mismatches']} sent/not-sent "
              f"mismatches, tracker IoU {'-' if iou is None else f'{iou:.3f}'}")
        for name, path in outputs.items():
            print(f"{name}: {path}")
    return 0


def write_outputs(recording, result, video: str | None, plot: str | None, tlog: str | None,
                  progress: bool = True) -> dict:
    """The overlay video and flight plot a user asked for, their paths by name; a .tlog goes into the plot."""
    from companion.flight_plot import write_flight_plot
    from companion.overlay_video import write_overlay_video
    from companion.tlog import read_tlog

    outputs: dict[str, str] = {}
    if video:
        outputs["video"] = write_overlay_video(recording, result, video, progress=progress)["path"]
    if plot:
        telemetry = read_tlog(tlog) if tlog else None
        outputs["plot"] = write_flight_plot(recording, result, plot, telemetry)["path"]
    return outputs
