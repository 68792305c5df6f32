"""`statrack probe`: the scale probe, how much of a wrong previous box's size the network's box
keeps (training/scale_probe.py). A diagnostic for recipes aimed at the size head."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .common import CommandError, benchmark_sequences


def _scales(text: str) -> tuple[float, ...]:
    try:
        scales = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise CommandError(f"--scales must be a comma list of numbers, got {text!r}") from None
    if not scales or any(not s > 0 for s in scales):
        raise CommandError(f"--scales must be positive numbers, got {text!r}")
    return scales


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("probe", help="scale probe: does the size head measure the target or copy the search crop?",
                       description="Searches each frame around the true centre with the true box scaled by each "
                                   "--scales value and compares the network's own box (no post-processing) with "
                                   "the truth. Prints the log size error per scale and the follow, the slope of "
                                   "that error against log(scale): 0 when the head measures the target, 1 when "
                                   "it copies the crop.")
    p.add_argument("--tracker", default="demo", help="a spiking tracker: demo (default), a model name, or a checkpoint")
    p.add_argument("--checkpoint", help="weights for the model named by --tracker")
    p.add_argument("--dataset", default="synthetic", help="as statrack eval (default synthetic)")
    p.add_argument("--root", help="benchmark folder (not for synthetic / rendered)")
    p.add_argument("--sequences", help="comma-separated subset of sequence names")
    p.add_argument("--seeds", default="7000-7015", help="synthetic / rendered: seed range A-B or list (default "
                   "7000-7015, seeds no shipped recipe trains or benchmarks on)")
    p.add_argument("--frames", type=int, default=11, help="synthetic / rendered: frames per sequence (default 11)")
    p.add_argument("--scales", help="comma list of previous-box scales to search at, relative to the true box "
                   "(default: training.scale_probe.DEFAULT_SCALES, 0.7 to 1.4)")
    p.add_argument("--mode", choices=["integer", "spikes"], default="integer")
    p.add_argument("--out", help="folder for probe.json and scale_probe.png")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from tracker.factory import create_tracker
    from tracker.runtime import RuntimeConfig, SpikingTracker
    from training.scale_probe import DEFAULT_SCALES, probe_scales, raw_runtime, scale_probe_plot

    scales = _scales(args.scales) if args.scales is not None else DEFAULT_SCALES
    if args.tracker.startswith("opencv-"):
        raise CommandError("the scale probe reads a spiking tracker's network; OpenCV trackers have none")
    tracker = create_tracker(args.tracker, args.checkpoint, raw_runtime(RuntimeConfig(mode=args.mode)))
    if not isinstance(tracker, SpikingTracker):
        raise CommandError(f"{args.tracker} is not a spiking tracker")
    sequences = benchmark_sequences(args.dataset, args.root, args.sequences, args.seeds, args.frames)
    result = probe_scales(tracker, sequences, scales, progress=not args.json)
    report = {"tracker": args.tracker, "checkpoint": args.checkpoint, "dataset": args.dataset,
              **result.to_dict()}
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "probe.json").write_text(json.dumps(report, indent=2) + "\n")
        scale_probe_plot(result, f"{args.tracker} on {args.dataset}", out / "scale_probe.png")
    if args.json:
        sys.stdout.write(json.dumps(report, indent=2) + "\n")
        return 0
    print(f"scale probe: {args.tracker} on {args.dataset}, {result.sequences} sequences"
          + (f", {result.skipped} searches skipped (box outside the frame)" if result.skipped else ""))
    print(f"{'scale':>6s} {'samples':>8s} {'size err':>9s} {'IQR':>17s} {'aspect':>7s} {'centre':>7s} {'IoU':>6s}")
    for r in result.rows:
        print(f"{r.scale:6.2f} {r.samples:8d} {r.size_error:+9.3f} [{r.size_error_q25:+7.3f},{r.size_error_q75:+7.3f}] "
              f"{r.aspect_error:7.3f} {r.centre_error:7.3f} {r.iou:6.3f}")
    print(f"follow {result.follow:.3f} (0: measures the target, 1: copies the search crop)")
    if args.out:
        print(f"wrote {args.out}/probe.json and scale_probe.png")
    return 0
