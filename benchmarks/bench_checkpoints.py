"""Checkpoints of one architecture timed side by side, frame by frame in turn, in one process.

    python benchmarks/bench_checkpoints.py tracker/weights/statrack_demo.pt tracker/weights/statrack_demo_v5.pt

Why interleaved: two `statrack bench tracker` runs one after the other on a shared 2-core
machine differ by 20-30% from the load of the moment alone. Here every round times one frame of
each checkpoint in turn on the same frames, so load that comes and goes falls on all of them
alike, and the ratio of their medians is what differs between the weights. Each tracker runs
the path `statrack fly` picks (`--path auto`: int8 on a checkpoint on the grid) with the
post-processing that flies, at one torch thread unless --threads says otherwise. The network's
work does not depend on its weights; the crops it is fed do (a box grown over the frame is a
larger region to resample), so the time of the network alone is reported beside the frame's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tracker.bench import BenchSettings, cpu_model, moving_frames  # noqa: E402
from tracker.runtime import RuntimeConfig, SpikingTracker  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="+", help="two or more checkpoints of one architecture")
    parser.add_argument("--frames", type=int, default=300, help="timed rounds (after the warm-up)")
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    if len(args.checkpoints) < 2:
        parser.error("give at least two checkpoints to compare")
    torch.set_num_threads(args.threads)
    frames, box = moving_frames(BenchSettings(seed=0), args.frames + args.warmup + 1)
    trackers = [SpikingTracker.from_checkpoint(path, RuntimeConfig()) for path in args.checkpoints]
    networks = [tracker.model for tracker in trackers]
    for tracker in trackers:
        tracker.init(frames[0], box)
    frame_ms: list[list[float]] = [[] for _ in trackers]
    network_ms: list[list[float]] = [[] for _ in trackers]
    for i, frame in enumerate(frames[1:]):
        for k, tracker in enumerate(trackers):
            start = time.perf_counter()
            tracker.update(frame)
            elapsed = (time.perf_counter() - start) * 1e3
            inputs = tracker.last_inputs
            start = time.perf_counter()
            with torch.inference_mode():
                networks[k](*inputs)
            network = (time.perf_counter() - start) * 1e3
            if i >= args.warmup:
                frame_ms[k].append(elapsed)
                network_ms[k].append(network)
    first_frame, first_network = np.median(frame_ms[0]), np.median(network_ms[0])
    rows = []
    print(f"CPU: {cpu_model()}, {args.threads} torch thread(s), {args.frames} rounds, torch {torch.__version__}")
    print(f"{'checkpoint':48s} {'path':6s} {'frame ms':>9s} {'x first':>8s} {'network ms':>11s} {'x first':>8s}")
    for path, tracker, f_ms, n_ms in zip(args.checkpoints, trackers, frame_ms, network_ms):
        row = {"checkpoint": path, "path": tracker.config.path, "frame_median_ms": float(np.median(f_ms)),
               "network_median_ms": float(np.median(n_ms))}
        row["frame_ratio_to_first"] = row["frame_median_ms"] / first_frame
        row["network_ratio_to_first"] = row["network_median_ms"] / first_network
        rows.append(row)
        print(f"{path:48s} {row['path']:6s} {row['frame_median_ms']:9.2f} {row['frame_ratio_to_first']:8.3f} "
              f"{row['network_median_ms']:11.2f} {row['network_ratio_to_first']:8.3f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"cpu": cpu_model(), "threads": args.threads, "rounds": args.frames,
                                         "torch": torch.__version__, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
