"""`statrack eval`: one-pass evaluation of trackers on a benchmark, with tables, plots and JSON."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

from tracker.paths import DEFAULT_PATH, DEFAULT_POSTPROCESS, PATHS, POSTPROCESS

from .common import CommandError, benchmark_sequences
from .threads import add_threads_argument, requested_threads


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="one-pass evaluation on a benchmark (success/precision, table, plots)",
                       description="Runs each tracker over the benchmark (resuming finished sequences), then scores "
                                   "them like the OTB/UAV toolkits and writes table.md, table.csv, sequences.md, "
                                   "sequences.csv, report.json and plots under --out.")
    p.add_argument("--dataset", required=True, help="otb, dtb70, sot-train, uav123, uav123_10fps, uav20l, visdrone, "
                   "uavdt, uavtrack112, synthetic, or rendered (sim_bridge's camera)")
    p.add_argument("--root", help="benchmark folder (not for synthetic)")
    p.add_argument("--tracker", action="append", required=True,
                   help="statrack, statrack_s, a checkpoint, opencv-mil, ... (repeat to compare in one run)")
    p.add_argument("--checkpoint", help="weights for the spiking trackers named by --tracker")
    p.add_argument("--out", required=True, help="output folder (results/, plots/, tables, report.json)")
    p.add_argument("--sequences", help="comma-separated subset of sequence names")
    p.add_argument("--seeds", default="5000-5029", help="synthetic / rendered: seed range A-B (inclusive) or list")
    p.add_argument("--frames", type=int, default=120, help="synthetic / rendered: frames per sequence")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (one sequence each); they share "
                   "--threads: each runs max(1, threads // workers) torch threads")
    add_threads_argument(p, why="another busy process on the machine makes a second thread wait on its core",
                         extra="with --workers W, the threads of all workers together, max(1, N // W) each")
    p.add_argument("--mode", choices=["integer", "spikes"], default="integer")
    p.add_argument("--path", choices=["auto", *PATHS], default=DEFAULT_PATH,
                   help="spiking trackers' compute path (default auto, as statrack fly: int8 for a checkpoint on "
                        "the int8 weight grid, the reference otherwise; both give the reference's boxes)")
    p.add_argument("--postprocess", choices=list(POSTPROCESS), default=DEFAULT_POSTPROCESS,
                   help=f"spiking trackers' box post-processing (default {DEFAULT_POSTPROCESS}, as statrack fly "
                        "and RuntimeConfig()): damped (size damped by score, box held when the score is low, one "
                        "network pass a frame), damped-flip (damped, with the maps averaged over the mirrored "
                        "crops, twice the network time) or ostrack (the network's box as is, as the paper's "
                        "toolkit)")
    p.add_argument("--json", action="store_true", help="print the JSON report")
    p.set_defaults(run=run)


def tracker_specs(args: argparse.Namespace) -> list:
    """One training.evaluate.TrackerSpec per --tracker, with this run's checkpoint, mode, path and
    post-processing (their defaults give `RuntimeConfig()`, what statrack fly flies)."""
    from training.evaluate import TrackerSpec

    return [TrackerSpec(t, None if t.startswith("opencv-") else args.checkpoint, args.mode, path=args.path,
                        postprocess=args.postprocess) for t in args.tracker]


def run(args: argparse.Namespace) -> int:
    threads = requested_threads(args)
    if args.workers < 1:
        raise CommandError(f"--workers must be at least 1, got {args.workers}")
    from tracker.threads import set_torch_threads, threads_per_worker
    from training.evaluate import ResultMismatchError, run_benchmark
    from training.report import analyse, table_rows

    set_torch_threads(threads if args.workers == 1 else threads_per_worker(threads, args.workers))
    sequences = benchmark_sequences(args.dataset, args.root, args.sequences, args.seeds, args.frames)
    specs = tracker_specs(args)
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise CommandError(f"two trackers would share a result folder: {labels}")
    from tracker.factory import create_tracker

    for spec in specs:  # fail fast, before any worker starts, on a bad name, checkpoint or option
        try:
            runtime = spec.runtime()
        except ValueError as exc:
            raise CommandError(str(exc)) from None
        # on the reference path: checking a name must not cost an int8 fitting or a compile
        create_tracker(spec.name, spec.checkpoint, replace(runtime, backend="torch", path="reference"))
    try:
        run_benchmark(specs, sequences, args.out, workers=args.workers, progress=not args.json, threads=threads)
    except ResultMismatchError as exc:
        raise CommandError(str(exc)) from None
    run_info = {"torch_threads": threads, "workers": args.workers,
                "threads_per_worker": threads if args.workers == 1 else threads_per_worker(threads, args.workers)}
    report = analyse(args.out, args.dataset, sequences, labels, run=run_info)
    if args.json:
        sys.stdout.write(json.dumps(report, indent=2) + "\n")
    else:
        print(f"{args.dataset}: {len(sequences)} sequences, {run_info['threads_per_worker']} torch thread(s) "
              f"per tracker process" + (f" in {args.workers} workers" if args.workers > 1 else ""))
        print(f"{'tracker':24s} {'Prec.':>6s} {'Succ.':>6s} {'NPrec.':>6s} {'FPS':>7s} {'mJ':>8s}")
        for r in table_rows(report):
            print(f"{r['tracker']:24s} {r['prec']:>6s} {r['succ']:>6s} {r['norm_prec']:>6s} {r['fps']:>7s} "
                  f"{r['energy_mj']:>8s}")
        print(f"wrote {args.out}/table.md, table.csv, sequences.md, sequences.csv, report.json and plots/")
    return 0
