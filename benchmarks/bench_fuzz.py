"""MAVLink fuzzing at full count: seeded random and mutated packets into the companion's
autopilot link, its ground-station path and the simulator process (companion/fuzzing.py).

    python benchmarks/bench_fuzz.py [--packets 100000] [--seed 0] [--targets link,gcs,sim] [--json FILE]

Prints, per target, packets per second (generation, sending and the checks after each packet
or batch included) and the pass/fail result with the count of each broken check and its first
failure (seed, packet index and hex: `companion.fuzzing.fuzz_packet(seed, index, target)`
rebuilds it). Exits 1 when a target failed. The link targets are driven one packet at a time,
so their rate is bound by the receiver thread's round trip; the simulator is driven in
batches of 100 closed by a TIMESYNC round trip.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.fuzzing import TARGETS, FuzzReport, run_fuzz  # noqa: E402
from tracker.bench import cpu_model  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--packets", type=int, default=100_000, help="packets per target")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--targets", default=",".join(TARGETS), help="comma-separated: link, gcs, sim")
    parser.add_argument("--json", metavar="FILE", help="write the reports as JSON")
    args = parser.parse_args(argv)
    targets = [t for t in args.targets.split(",") if t]
    print(f"{cpu_model()}, {os.cpu_count()} CPUs; {args.packets} packets per target, seed {args.seed}", flush=True)

    def show(report: FuzzReport) -> None:
        print(report.summary(), flush=True)
        for note in report.notes:
            print(f"  note: {note}", flush=True)

    start = time.monotonic()
    reports = run_fuzz(args.packets, args.seed, targets, progress=show)
    wall = time.monotonic() - start
    passed = all(r.passed for r in reports)
    print(f"{'PASS' if passed else 'FAIL'}: {len(reports)} targets in {wall:.0f} s", flush=True)
    if args.json:
        out = {"cpu": cpu_model(), "cpus": os.cpu_count(), "packets": args.packets, "seed": args.seed,
               "wall_s": round(wall, 1), "passed": passed, "targets": {r.target: r.to_dict() for r in reports}}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
