"""Follow-loop timing in the embedded simulator: frame-to-setpoint latency and setpoint jitter,
with the simulator's true box and with a spiking tracker, side by side in one run.

    python benchmarks/bench_follow.py [--seconds 20] [--trackers truth,statrack_demo] [--json FILE]

Latency is from a frame's capture to the first setpoint computed from the estimate that frame
updated; jitter is the spread of the intervals between setpoints (nominal 50 ms at 20 Hz).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--trackers", default="truth,statrack_demo")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in [t for t in args.trackers.split(",") if t]:
            report_path = Path(tmp) / f"{name}.json"
            subprocess.run([sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "fly", "--sim",
                            "--tracker", name, "--seconds", str(args.seconds), "--report", str(report_path)],
                           check=True, stdout=subprocess.DEVNULL)
            r = json.loads(report_path.read_text())
            results[name] = {"latency_ms": r["latency_ms"], "setpoint_interval_ms": r["setpoint_interval_ms"],
                             "setpoint_rate_hz": r["setpoint_rate_hz"], "frames": r["frames"]}
            lat, jit = r["latency_ms"], r["setpoint_interval_ms"]
            print(f"{name:14s} latency p50 {lat['p50']:.1f} ms p99 {lat['p99']:.1f} ms | setpoints "
                  f"{r['setpoint_rate_hz']:.2f} Hz, interval p50 {jit['p50']:.1f} ms p99 {jit['p99']:.1f} ms "
                  f"std {jit['std']:.2f} ms | {r['frames'] / args.seconds:.1f} frames/s processed")
    names = list(results)
    if len(names) == 2:
        a, b = (results[n]["latency_ms"]["p50"] for n in names)
        print(f"latency ratio {names[1]} / {names[0]}: x{b / a:.2f}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
