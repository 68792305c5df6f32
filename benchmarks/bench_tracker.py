"""Tracker speed benchmark: `SpikingTracker.update` for STATrack and STATrack-S on the reference
and the exact int8 path by default (all paths and both modes with --paths all --modes all),
side by side in one process. Prints an estimate of its time, the figures and a table;
`--json FILE` writes the full report. Same code and defaults as `statrack bench tracker`.

    python benchmarks/bench_tracker.py [--frames 30] [--paths all] [--threads N] [--json runs/bench_tracker.json]
"""

from __future__ import annotations

import argparse
import sys

from companion.cli import main

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames")
    parser.add_argument("--warmup")
    parser.add_argument("--models")
    parser.add_argument("--modes")
    parser.add_argument("--paths")
    parser.add_argument("--threads")
    parser.add_argument("--json", dest="out", help="write the JSON report here")
    args = parser.parse_args()
    argv = ["bench", "tracker"]
    for name in ("frames", "warmup", "models", "modes", "paths", "threads", "out"):
        value = getattr(args, name)
        if value is not None:  # unset: the command's own default
            argv += [f"--{name}", value]
    sys.exit(main(argv))
