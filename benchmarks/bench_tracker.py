"""Tracker speed benchmark: `SpikingTracker.update` for STATrack and STATrack-S, integer mode
vs binary-spike mode, side by side in one process. Prints figures and ratios; `--json FILE`
writes the full report. Same code as `statrack bench tracker`.

    python benchmarks/bench_tracker.py [--frames 30] [--warmup 5] [--json runs/bench_tracker.json]
"""

from __future__ import annotations

import argparse
import sys

from companion.cli import main

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", default="30")
    parser.add_argument("--warmup", default="5")
    parser.add_argument("--models", default="statrack,statrack_s")
    parser.add_argument("--json", dest="out", help="write the JSON report here")
    args = parser.parse_args()
    argv = ["bench", "tracker", "--frames", args.frames, "--warmup", args.warmup, "--models", args.models]
    if args.out:
        argv += ["--out", args.out]
    sys.exit(main(argv))
