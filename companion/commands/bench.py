"""`statrack bench tracker`: frames per second of the spiking tracker, integer vs spike mode."""

from __future__ import annotations

import argparse

from .common import CommandError, emit_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="speed benchmarks", description="Speed benchmarks, printed as figures "
                       "and ratios measured side by side in one run.")
    what = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    t = what.add_parser("tracker", help="SpikingTracker.update FPS in integer and spike mode")
    t.add_argument("--models", default="statrack,statrack_s", help="comma-separated models")
    t.add_argument("--checkpoint", help="time this checkpoint instead of random weights (random weights are put "
                   "on the int8 grid so that the int8 path runs; a float checkpoint skips it)")
    t.add_argument("--frames", type=int, default=30, help="timed frames per mode (after warm-up)")
    t.add_argument("--warmup", type=int, default=5)
    t.add_argument("--modes", default="integer,spikes", help="inference modes timed on the reference path")
    t.add_argument("--paths", help="comma-separated compute paths timed in integer mode against the reference "
                   "(default: all of fast-fp32, fast-bf16, compiled-fp32, compiled-bf16, int8, compiled-int8, "
                   "onnxruntime, onnxruntime-int8; '' for none)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--json", action="store_true", help="print the JSON report")
    t.add_argument("--out", help="also write the JSON report to this file")
    t.set_defaults(run=run_tracker)


def run_tracker(args: argparse.Namespace) -> int:
    from tracker.bench import FAST_PATHS, BenchSettings, run_benchmark

    from tracker.config import named_configs

    if args.frames < 1 or args.warmup < 0:
        raise CommandError("--frames must be >= 1 and --warmup >= 0")
    settings = BenchSettings(frames=args.frames, warmup=args.warmup, seed=args.seed)
    models = [m for m in args.models.split(",") if m]
    modes = tuple(m for m in args.modes.split(",") if m)
    paths = FAST_PATHS if args.paths is None else tuple(p for p in args.paths.split(",") if p)
    unknown = ([m for m in models if m not in named_configs()] if not args.checkpoint else []) + \
        [m for m in modes if m not in ("integer", "spikes")] + [p for p in paths if p not in FAST_PATHS]
    if unknown:
        raise CommandError(f"unknown model, mode or path: {', '.join(unknown)} (models: {', '.join(named_configs())}; "
                           f"modes: integer, spikes; paths: {', '.join(FAST_PATHS)})")
    if not args.json:
        print(f"timing {', '.join(models)} in {', '.join(modes)} mode, {settings.frames} frames after "
              f"{settings.warmup} warm-up")
    report = run_benchmark(models, settings, modes, args.checkpoint, progress=not args.json, fast_paths=paths)
    emit_json(report, args.out, args.json)
    if not args.json:
        print(f"CPU: {report['cpu']} ({report['threads']} torch threads)")
        for name, entry in report["models"].items():
            print(f"{name}: max |integer - spikes| = {entry['max_abs_diff_integer_vs_spikes']:.2e} "
                  f"(mean firing rate {entry['mean_firing_rate']:.3f})"
                  + (f", spike mode {entry['spikes_over_integer_time']:.2f}x slower"
                     if "spikes_over_integer_time" in entry else ""))
            if "best" in entry:
                b = entry["best"]
                print(f"{name}: best exact path {b['path']} at {b['fps']:.2f} FPS (mean IoU vs reference "
                      f"{b['mean_iou_vs_reference']:.3f})")
    return 0
