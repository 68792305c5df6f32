"""How much an OpenCV baseline's benchmark figures move from one run to the next.

MIL draws its samples from a generator inside OpenCV that carries over from one tracker to the
next in a process and that cv2.setRNGSeed does not reset, so a single `statrack eval` run gives
one draw of its success AUC and precision, fixed only by the order in which the process ran its
sequences. This script runs the whole sequence set `--runs` times in one process, each run
starting from wherever the previous one left the generator, and prints each run's figures with
their median and range: the spread a one-run comparison against the baseline has to clear.

    python benchmarks/bench_baseline_spread.py --dataset sot-train --root DATA/sot-train \
        --sequences uav123_10fps_boat5,uav123_10fps_car14,uav123_10fps_person11,uavdt_S1606 --runs 10
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.commands.common import benchmark_sequences  # noqa: E402
from tracker.baselines import OpenCVTracker  # noqa: E402
from tracker.errors import StatrackError  # noqa: E402
from training.evaluate import track_sequence  # noqa: E402
from training.metrics import aggregate, score_sequence  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", required=True, help="as statrack eval: synthetic, rendered, sot-train, uav123, ...")
    ap.add_argument("--root", help="benchmark folder (not for synthetic / rendered)")
    ap.add_argument("--sequences", help="comma-separated sequence names (default: all)")
    ap.add_argument("--seeds", default="5000-5029", help="synthetic / rendered: seed range A-B or list")
    ap.add_argument("--frames", type=int, default=120, help="frames per generated sequence")
    ap.add_argument("--tracker", default="opencv-mil")
    ap.add_argument("--runs", type=int, default=10)
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    try:
        sequences = benchmark_sequences(args.dataset, args.root, args.sequences, args.seeds, args.frames)
    except StatrackError as exc:
        ap.error(str(exc))
    print(f"{args.tracker}: {len(sequences)} sequences, {args.runs} runs in one process")
    aucs, precisions, per_sequence = [], [], {s.name: [] for s in sequences}
    for run in tqdm(range(args.runs), desc="runs", unit="run"):
        scores = []
        for seq in sequences:
            _, boxes, _ = track_sequence(OpenCVTracker(args.tracker), seq)
            score = score_sequence(boxes, seq.ground_truth)
            scores.append(score)
            per_sequence[seq.name].append(score.precision)
        total = aggregate(scores)
        aucs.append(100 * total.auc)
        precisions.append(100 * total.precision)
        tqdm.write(f"run {run + 1:2d}: success AUC {aucs[-1]:5.1f}  precision {precisions[-1]:6.2f}")
    for label, values in (("success AUC", aucs), ("precision", precisions)):
        v = np.array(values)
        print(f"{label:12s} median {np.median(v):6.2f}  min {v.min():6.2f}  max {v.max():6.2f}")
    if len(sequences) <= 10:
        for name, values in per_sequence.items():
            v = np.array(values)
            print(f"  {name}: precision median {np.median(v):.3f}, range {v.min():.3f}-{v.max():.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
