"""`statrack energy`: per-layer MACs, measured firing rates and theoretical energy per frame."""

from __future__ import annotations

import argparse
import logging

from tqdm import tqdm

from tracker.paths import DEFAULT_POSTPROCESS, POSTPROCESS

from .common import CommandError, emit_json, first_box, frame_files, parse_box

log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("energy", help="theoretical energy per frame (MACs, firing rates, mJ)",
                       description="Counts MACs per layer at the model's RPM canvas, measures firing rates "
                                   "with hooks, and applies the paper's 45 nm energy model "
                                   "(E_MAC = 4.6 pJ, E_AC = 0.9 pJ).")
    p.add_argument("--model", default="statrack", help="named model (default: statrack)")
    p.add_argument("--checkpoint", help="checkpoint file (overrides --model)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--frames", help="folder of frames (or OTB sequence folder) to measure firing rates on")
    src.add_argument("--random", type=int, metavar="N", help="N random inputs (default 4 when --frames is absent)")
    p.add_argument("--box", help="initial box x,y,w,h for --frames (default: groundtruth_rect.txt or centre)")
    p.add_argument("--max-frames", type=int, default=100, help="at most this many frames of --frames")
    p.add_argument("--mode", choices=["integer", "spikes"], default="integer", help="inference mode to measure in")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the JSON report instead of the table")
    p.add_argument("--out", help="also write the JSON report to this file")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import torch  # here, not at import: every statrack command (sim too) imports this module

    from tracker.energy import EnergyMeter, random_inputs
    from tracker.frame_folders import read_rgb
    from tracker.spiking import FiringRateProbe

    from .common import build_tracker

    torch.manual_seed(args.seed)
    tracker = build_tracker(args.model, args.checkpoint, mode=args.mode)
    if not hasattr(tracker, "model"):
        raise CommandError(f"{args.model} is not a spiking model; energy applies to STATrack models only")
    model = tracker.model
    with EnergyMeter(model) as meter, FiringRateProbe(model) as probe:
        if args.frames:
            files = frame_files(args.frames)[: max(args.max_frames, 2)]
            if len(files) < 2:
                raise CommandError(f"{args.frames}: need at least 2 frames (one to initialise, one to measure)")
            first = read_rgb(files[0])
            box = parse_box(args.box) if args.box else first_box(args.frames)
            if box is None:
                h, w = first.shape[:2]
                box = (w * 3 / 8, h * 3 / 8, w / 4, h / 4)
            # The template crop is not a network forward; only update() frames are counted.
            tracker.init(first, box)
            for path in tqdm(files[1:], desc="energy", unit="frame", disable=args.json):
                tracker.update(read_rgb(path))
        else:
            n = args.random if args.random is not None else 4
            if n < 1:
                raise CommandError("--random needs N >= 1")
            gen = torch.Generator().manual_seed(args.seed)
            with torch.inference_mode():
                for _ in tqdm(range(n), desc="energy", unit="input", disable=args.json):
                    model(*random_inputs(model, 1, gen))
    report = meter.report(probe.rates())
    data = report.to_dict()
    emit_json(data, args.out, args.json)
    if not args.json:
        print(f"model {report.model}: {report.params / 1e6:.2f}M params, {report.frames} frames measured")
        print(f"{'layer':58s} {'kind':9s} {'MMACs':>9s} {'fr':>7s} {'mJ':>9s}")
        for layer in report.layers:
            print(f"{layer.name:58s} {layer.kind:9s} {layer.macs / 1e6:9.2f} {layer.firing_rate:7.4f} "
                  f"{layer.energy_mj:9.5f}")
        print(f"total {report.macs / 1e9:.3f} GMACs; mean firing rate {report.mean_firing_rate:.4f}")
        print(f"SNN energy {report.energy_mj:.3f} mJ/frame; dense ANN equivalent {report.ann_energy_mj:.3f} mJ/frame")
        flip = [name for name, preset in POSTPROCESS.items() if preset.get("flip_average")]
        if flip:
            one = "" if POSTPROCESS[DEFAULT_POSTPROCESS].get("flip_average") else " as statrack fly and eval run it"
            print(f"(one network pass a frame{one}; --postprocess {', '.join(flip)} runs two, the crops and their "
                  f"mirror images: about {2 * report.energy_mj:.3f} mJ per tracked frame)")
    return 0
