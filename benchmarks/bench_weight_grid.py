"""Why no fast path is exact on trained weights, and what would make one exact: weights on a
per-output-channel power-of-two-scaled int8 grid.

    python benchmarks/bench_weight_grid.py [--checkpoint F] [--frames 300] [--save grid.pt] [--json FILE]

A spike-fed conv sums (spike count) x (weight) products. With float weights the sum depends on
the order a kernel adds in, so channels-last or a folded BatchNorm changes the last bits, a
count at a rounding boundary flips, and the flip propagates through every later neuron layer.
With w = q * 2^e (q an int8, e per output channel) each product is an exact multiple of 2^e and
the sum is exact in fp32 whatever the order (it stays far below 2^24 units), so two kernels
agree bit for bit on those layers. This script rounds a checkpoint's conv and linear weights
onto that grid and compares, for the original and the grid model, the reference run with the
same network in channels-last memory (BatchNorm not folded) and with BatchNorm folded
(`tracker.fast.prepare_fast`): tracked box IoU over the bench clip and the largest score-map
difference on the reference's own crops, with each one's median FPS. `--save` writes the grid
model as a checkpoint, to score with `statrack eval --tracker FILE`.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tracker.base import iou  # noqa: E402
from tracker.bench import BenchSettings, bench_tracker, moving_frames, time_tracker  # noqa: E402
from tracker.checkpoint import load_checkpoint, save_checkpoint  # noqa: E402
from tracker.fast import prepare_fast  # noqa: E402
from tracker.model import STATrack  # noqa: E402


def weights_on_grid(model: STATrack) -> STATrack:
    """A copy whose conv / linear weights are q * 2^e, q in [-127, 127], e per output channel."""
    grid = copy.deepcopy(model)
    with torch.no_grad():
        for module in grid.modules():
            if isinstance(module, (torch.nn.Conv1d, torch.nn.Conv2d, torch.nn.Linear)):
                w = module.weight
                amax = w.abs().flatten(1).amax(1).clamp_min(1e-12)
                step = torch.pow(2.0, torch.ceil(torch.log2(amax / 127))).view(-1, *([1] * (w.dim() - 1)))
                w.copy_(torch.round(w / step).clamp(-127, 127) * step)
    return grid


def compare(model: STATrack, frames: list[np.ndarray], box: tuple) -> dict[str, dict[str, float]]:
    reference = bench_tracker(model, "integer")
    inputs: list = []
    ref_timing, ref_boxes = time_tracker(reference, frames, box, 5, inputs)
    with torch.inference_mode():
        ref_scores = [model(*crops).score for crops in inputs]
    variants = {"channels-last": copy.deepcopy(model).eval().to(memory_format=torch.channels_last),
                "BatchNorm folded": prepare_fast(model)}
    out = {"reference": {"fps": ref_timing["fps"]}}
    for name, variant in variants.items():
        timing, boxes = time_tracker(bench_tracker(variant, "integer"), frames, box, 5)
        ious = np.array([iou(a, b) for a, b in zip(boxes, ref_boxes)])
        with torch.inference_mode():
            diff = max(float((variant(*(c.contiguous(memory_format=torch.channels_last) for c in crops)).score
                              - s).abs().max()) for crops, s in zip(inputs, ref_scores))
        out[name] = {"fps": timing["fps"], "speed_ratio_vs_reference": timing["fps"] / ref_timing["fps"],
                     "tracked_mean_iou": float(ious.mean()), "tracked_min_iou": float(ious.min()),
                     "same_crops_max_score_diff": diff}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default="tracker/weights/statrack_demo.pt")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--save", help="write the grid model here as a checkpoint")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    model, meta = load_checkpoint(args.checkpoint)
    grid = weights_on_grid(model)
    frames, box = moving_frames(BenchSettings(), args.frames + 1)
    results = {"checkpoint": args.checkpoint, "frames": args.frames, "threads": torch.get_num_threads()}
    for name, m in (("trained weights", model), ("weights on the int8 grid", grid)):
        results[name] = compare(m, frames, box)
        print(f"{name:26s} reference         {results[name]['reference']['fps']:.1f} FPS")
        for variant, r in list(results[name].items())[1:]:
            print(f"{name:26s} {variant:17s} {r['fps']:.1f} FPS (x{r['speed_ratio_vs_reference']:.2f}), "
                  f"tracked IoU vs its reference {r['tracked_mean_iou']:.3f} (min {r['tracked_min_iou']:.3f}), "
                  f"same crops max score diff {r['same_crops_max_score_diff']:.1e}")
    if args.save:
        note = f"{args.checkpoint} rounded onto the int8 power-of-two grid"
        save_checkpoint(args.save, grid, {**meta, "weights": note})
        print(f"wrote {args.save}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
