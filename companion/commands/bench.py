"""`statrack bench tracker`: frames per second of the spiking tracker on the reference and the
fast paths, each compared with the reference's boxes, with an estimate of its time before it
starts and a table of the figures at the end."""

from __future__ import annotations

import argparse

from tracker.bench_plan import (ALL, DEFAULT_MODELS, DEFAULT_MODES, DEFAULT_PATHS, FAST_PATHS, MODES,
                                format_duration, parse_choice_list)

from .common import CommandError, emit_json
from .threads import add_threads_argument, apply_threads


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="speed benchmarks", description="Speed benchmarks, printed as figures "
                       "and ratios measured side by side in one run.")
    what = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    t = what.add_parser("tracker", help="SpikingTracker.update FPS on the reference and the fast paths",
                        description="Times the reference and, by default, the fast paths that give its boxes bit "
                                    "for bit (what statrack fly --path auto picks between) of statrack and "
                                    "statrack_s in integer mode: a few minutes on two cores. It prints an "
                                    "estimate of its time first. --paths all --modes all times everything (past "
                                    "15 minutes on two AVX2 cores).")
    t.add_argument("--models", default=",".join(DEFAULT_MODELS), help="comma-separated models")
    t.add_argument("--checkpoint", help="time this checkpoint instead of random weights (random weights are put "
                   "on the int8 grid so that the int8 path runs; a float checkpoint skips it)")
    t.add_argument("--frames", type=int, default=30, help="timed frames per run (after warm-up)")
    t.add_argument("--warmup", type=int, default=5)
    t.add_argument("--modes", help=f"inference modes timed on the reference path, comma-separated, or {ALL} "
                   f"(default: {','.join(DEFAULT_MODES)}; choices {', '.join(MODES)})")
    t.add_argument("--paths", help=f"compute paths timed in integer mode against the reference, comma-separated, "
                   f"{ALL} ({', '.join(FAST_PATHS)}), or '' for none (default: {','.join(DEFAULT_PATHS)}, the exact "
                   f"path that --path auto picks; compiled-int8 is exact too, but compiles for minutes first)")
    add_threads_argument(t, why="as statrack fly, so that the figures are what a flight gets")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--json", action="store_true", help="print the JSON report")
    t.add_argument("--out", help="also write the JSON report to this file")
    t.set_defaults(run=run_tracker)


def bench_selection(args: argparse.Namespace) -> tuple[list[str], tuple[str, ...], tuple[str, ...]]:
    """(models, modes, fast paths) a run times; CommandError for an unknown word."""
    from tracker.config import named_configs

    models = [m for m in args.models.split(",") if m]
    unknown = [m for m in models if m not in named_configs()] if not args.checkpoint else []
    if unknown:
        raise CommandError(f"unknown model: {', '.join(unknown)} (models: {', '.join(named_configs())})")
    try:
        modes = parse_choice_list(args.modes, DEFAULT_MODES, MODES, "mode")
        paths = parse_choice_list(args.paths, DEFAULT_PATHS, FAST_PATHS, "path")
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if not modes:
        raise CommandError("--modes needs at least one mode")
    return models, modes, paths


def fps_table(report: dict) -> list[str]:
    """One row per model and run: FPS, median and p99 ms, speed and box IoU against the reference."""
    lines = [f"{'model':13s} {'run':16s} {'FPS':>8s} {'median ms':>10s} {'p99 ms':>9s} {'x ref':>6s} "
             f"{'IoU vs ref':>10s} {'exact':>5s}"]
    for name, entry in report["models"].items():
        for mode in ("integer", "spikes"):
            if mode in entry:
                f = entry[mode]
                ratio = f"{f['fps'] / entry['integer']['fps']:.2f}" if "integer" in entry else "-"
                lines.append(f"{name:13s} {'reference ' + mode:16s} {f['fps']:8.2f} {f['median_ms']:10.1f} "
                             f"{f['p99_ms']:9.1f} {ratio:>6s} {'-':>10s} {'-':>5s}")
        for path, f in entry.get("paths", {}).items():
            if "skipped" in f:
                lines.append(f"{name:13s} {path:16s} skipped ({f['skipped']})")
                continue
            exact = f["max_score_diff_vs_reference"] == 0.0 and f["min_iou_vs_reference"] == 1.0
            lines.append(f"{name:13s} {path:16s} {f['fps']:8.2f} {f['median_ms']:10.1f} {f['p99_ms']:9.1f} "
                         f"{f['speed_ratio_vs_reference']:6.2f} {f['mean_iou_vs_reference']:10.3f} "
                         f"{'yes' if exact else 'no':>5s}")
    return lines


def run_tracker(args: argparse.Namespace) -> int:
    threads = apply_threads(args)  # first: a bad count is refused before anything is built
    if args.frames < 1 or args.warmup < 0:
        raise CommandError("--frames must be >= 1 and --warmup >= 0")
    models, modes, paths = bench_selection(args)
    from tracker.bench import BenchSettings, run_benchmark

    settings = BenchSettings(frames=args.frames, warmup=args.warmup, seed=args.seed)
    if not args.json:
        print(f"timing {', '.join([args.checkpoint] if args.checkpoint else models)}: reference in "
              f"{', '.join(modes)} mode, {'paths ' + ', '.join(paths) if paths else 'no fast paths'}; "
              f"{settings.frames} frames after {settings.warmup} warm-up, {threads} torch thread"
              f"{'' if threads == 1 else 's'}", flush=True)
    report = run_benchmark(models, settings, modes, args.checkpoint, progress=not args.json, fast_paths=paths)
    emit_json(report, args.out, args.json)
    if not args.json:
        print(f"CPU: {report['cpu']} ({report['threads']} torch thread{'' if report['threads'] == 1 else 's'})")
        for line in fps_table(report):
            print(line)
        for name, entry in report["models"].items():
            diff = entry["max_abs_diff_integer_vs_spikes"]
            print(f"{name}: mean firing rate {entry['mean_firing_rate']:.3f}"
                  + ("" if diff is None else f", max |integer - spikes| = {diff:.2e}")
                  + (f", spike mode {entry['spikes_over_integer_time']:.2f}x slower"
                     if "spikes_over_integer_time" in entry else ""))
            if "best" in entry:
                b = entry["best"]
                print(f"{name}: best exact path {b['path']} at {b['fps']:.2f} FPS (mean IoU vs reference "
                      f"{b['mean_iou_vs_reference']:.3f})")
        print(f"took {format_duration(report['wall_s'])} (estimated {format_duration(report['estimate_s'])})")
    return 0
