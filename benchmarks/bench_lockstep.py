"""Lockstep speed: simulated seconds per wall second of a whole follow mission, with the
simulator's true box and with the shipped spiking model, side by side in one run.

    python benchmarks/bench_lockstep.py [--seconds 120] [--trackers truth,demo] [--json FILE]

Each tracker flies `statrack fly --sim --lockstep --scenario demo --seconds N --no-record`.
"mission" is the mission's simulated time (boot, takeoff and the follow) and its wall time;
"process" adds the start-up (imports, the simulator's start, the model's load) as a user waits
for it. In lockstep the spiking run costs about frames x the tracker's frame time plus the
rendering; the truth run is bound by the exchange with the simulator and the rendering.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tracker.bench import cpu_model  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=120.0, help="follow time of each mission")
    parser.add_argument("--trackers", default="truth,demo")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    print(f"{cpu_model()}, {os.cpu_count()} CPUs; demo scenario, seed {args.seed}, {args.seconds:g} s follow")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in [t for t in args.trackers.split(",") if t]:
            report_path = Path(tmp) / f"{name}.json"
            start = time.monotonic()
            subprocess.run([sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "fly", "--sim",
                            "--lockstep", "--scenario", "demo", "--tracker", name, "--seed", str(args.seed),
                            "--seconds", str(args.seconds), "--no-record", "--report", str(report_path)],
                           check=True, stdout=subprocess.DEVNULL)
            process_s = time.monotonic() - start
            r = json.loads(report_path.read_text())
            sim_s, wall_s = r["mission_time_s"], r["wall_time_s"]
            results[name] = {"mission_sim_s": sim_s, "mission_wall_s": wall_s, "process_wall_s": round(process_s, 2),
                             "sim_s_per_wall_s": sim_s / wall_s, "frames": r["frames"],
                             "wall_ms_per_frame": 1e3 * wall_s / max(r["frames"], 1),
                             "in_view_fraction": r["in_view_fraction"], "end_state": r["end_state"]}
            print(f"{name:8s} mission {sim_s:7.1f} s simulated in {wall_s:6.1f} s wall: "
                  f"x{sim_s / wall_s:5.2f} real time | process {process_s:6.1f} s | {r['frames']} frames, "
                  f"{results[name]['wall_ms_per_frame']:.1f} ms wall a frame | in view "
                  f"{100 * (r['in_view_fraction'] or 0):.1f}%, end {r['end_state']}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"cpu": cpu_model(), "results": results}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
