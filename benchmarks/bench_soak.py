"""Soak: one long lockstep follow mission, with the companion process's memory (RSS), thread
count and open descriptors and the recording's size sampled every simulated minute, judged by
the rule in companion/soak.py (written down first in docs/experiments/2026-12-18-soak.md).

    python benchmarks/bench_soak.py --tracker truth|demo [--minutes 60] [--out DIR] [--record]

The mission is `statrack fly --sim --lockstep --scenario endurance --seed 0 --sample-resources 60`
with one torch thread (and OMP_NUM_THREADS=1), followed for --minutes (plus one second, so the
last minute's sample is taken inside the follow). The endurance scenario keeps its target
followable for hours (one steady circle, nothing in the way: sim_bridge/world.py); in the demo
and random scenarios the shipped model loses its target within minutes, and a lost target ends
the mission (the lost ladder's return), which would end the soak with it.
A row is printed per sampled minute as the flight goes; at the end a summary with the verdict,
DIR/soak.json (samples, verdict, the fly report) and, with matplotlib, DIR/soak.png.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.soak import SoakRule, bytes_per_hour, judge  # noqa: E402
from tracker.bench import cpu_model  # noqa: E402

SAMPLE_LINE = re.compile(r"resources t=(?P<t>[\d.]+) s rss=(?P<rss>[\d.]+|-) MB threads=(?P<threads>\S+) "
                         r"fds=(?P<fds>\S+) file=(?P<file>\S+) bytes")
HEADER = f"{'minute':>6} {'RSS MB':>8} {'threads':>7} {'fds':>4} {'recording MB':>12} {'simulator MB':>12}"


def fly_command(args: argparse.Namespace, out: Path) -> list[str]:
    cmd = [sys.executable, "-m", "companion.cli", "--log-level", "INFO", "fly", "--sim", "--lockstep",
           "--scenario", args.scenario, "--seed", str(args.seed), "--tracker", args.tracker, "--threads", "1",
           "--seconds", str(args.minutes * 60 + 1), "--quiet", "--sample-resources", str(args.interval),
           "--report", str(out / "report.json")]
    return cmd + (["--record", str(out / "flight.mcap")] if args.record else ["--no-record"])


def _row(sample: dict) -> str:
    mb = "-" if sample.get("file_bytes") is None else f"{sample['file_bytes'] / 1e6:.1f}"
    sim = (sample.get("others_rss_mb") or {}).get("simulator")
    return (f"{sample['t'] / 60:6.1f} {sample['rss_mb']:8.1f} {sample['threads']:>7} {sample['fds']:>4} "
            f"{mb:>12} {'-' if sim is None else f'{sim:.1f}':>12}")


def fly(cmd: list[str], log_path: Path) -> int:
    """Run the mission, its log into `log_path`; print each sample's row as it is logged."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    print(HEADER, flush=True)
    with open(log_path, "w") as log_file:
        proc = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.PIPE, text=True, env=env)
        for line in proc.stderr:
            log_file.write(line)
            m = SAMPLE_LINE.search(line)
            if m:
                log_file.flush()
                t, file = float(m["t"]), m["file"]
                print(f"{t / 60:6.1f} {m['rss']:>8} {m['threads']:>7} {m['fds']:>4} "
                      f"{'-' if file == 'None' else f'{int(file) / 1e6:.1f}':>12} {'(live)':>12}", flush=True)
        return proc.wait()


def plot(samples: list[dict], title: str, path: Path) -> bool:
    """RSS, threads, descriptors and the recording's size over simulated minutes; False without
    matplotlib."""
    try:
        import matplotlib
    except ImportError:
        return False
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    minutes = [s["t"] / 60 for s in samples]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    axes[0, 0].plot(minutes, [s["rss_mb"] for s in samples], marker=".", label="companion")
    sim = [(s.get("others_rss_mb") or {}).get("simulator") for s in samples]
    if any(v is not None for v in sim):
        axes[0, 0].plot(minutes, [float("nan") if v is None else v for v in sim], marker=".", label="simulator")
    axes[0, 0].set_ylabel("RSS (MB)")
    axes[0, 0].legend(fontsize=8)
    axes[0, 1].step(minutes, [s["threads"] for s in samples], where="post")
    axes[0, 1].set_ylabel("threads")
    axes[1, 0].step(minutes, [s["fds"] for s in samples], where="post")
    axes[1, 0].set_ylabel("open descriptors")
    sizes = [s.get("file_bytes") for s in samples]
    if any(v is not None for v in sizes):
        axes[1, 1].plot(minutes, [float("nan") if v is None else v / 1e6 for v in sizes])
    axes[1, 1].set_ylabel("recording (MB)")
    for ax in axes[1]:
        ax.set_xlabel("simulated minutes of follow")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tracker", choices=["truth", "demo"], default="truth")
    parser.add_argument("--minutes", type=float, default=60.0, help="simulated minutes of follow")
    parser.add_argument("--out", default="runs/soak", help="folder for the report, log, JSON and plot")
    parser.add_argument("--record", action="store_true", help="record the flight (DIR/flight.mcap) and sample its size")
    parser.add_argument("--scenario", choices=["endurance", "demo", "random"], default="endurance")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--interval", type=float, default=60.0, help="seconds of mission time between samples")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rule = SoakRule(settled_s=min(300.0, args.minutes * 60 / 12), end_s=args.minutes * 60)
    cmd = fly_command(args, out)
    cpu = cpu_model()
    print(f"{cpu}, {os.cpu_count()} CPUs; {args.scenario} scenario, seed {args.seed}, tracker {args.tracker}, "
          f"{args.minutes:g} simulated minutes, sampled every {args.interval:g} s", flush=True)
    print(" ".join(cmd), flush=True)
    start = time.monotonic()
    code = fly(cmd, out / "fly.log")
    wall_s = time.monotonic() - start
    if not (out / "report.json").is_file():
        print(f"the flight wrote no report (exit {code}); see {out / 'fly.log'}")
        return 2
    report = json.loads((out / "report.json").read_text())
    samples = report.get("resources", {}).get("samples", [])
    verdict = judge(samples, rule)
    per_hour = bytes_per_hour(samples)
    print("\n" + HEADER)
    for s in samples:
        print(_row(s))
    print(f"\nend state {report['end_state']}, {report['frames']} frames, in view "
          f"{100 * (report['in_view_fraction'] or 0):.1f}%, {len(report['safety_events'])} safety events; "
          f"mission {report['mission_time_s']:.0f} s simulated in {report['wall_time_s']:.0f} s wall "
          f"(process {wall_s:.0f} s)")
    for name, check in verdict.get("checks", {}).items():
        if name == "rss":
            print(f"RSS {check['reference_mb']:.1f} MB at {rule.settled_s / 60:g} min -> {check['end_mb']:.1f} MB at "
                  f"{rule.end_s / 60:g} min: {100 * check['growth']:+.2f}% (limit +{100 * rule.rss_growth:g}%) "
                  f"{'pass' if check['passed'] else 'FAIL'}")
        elif "reference" in check:
            print(f"{name} {check['reference']} -> {check['end']} (max {check['max']}): "
                  f"{'pass' if check['passed'] else 'FAIL'}")
    if per_hour is not None:
        print(f"recording {per_hour / 1e6:.0f} MB per hour of follow; file {report['recording']['bytes'] / 1e6:.0f} MB, "
              f"{report['recording']['images']} frames, {report['recording']['images_dropped']} dropped")
    print(f"{'PASS' if verdict['passed'] else 'FAIL'}: {verdict['why']}", flush=True)
    result = {"cpu": cpu, "cpus": os.cpu_count(), "date": datetime.now(timezone.utc).strftime("%Y-%m-%d"),
              "command": cmd, "tracker": args.tracker, "scenario": args.scenario, "seed": args.seed,
              "minutes": args.minutes, "process_wall_s": round(wall_s, 1), "verdict": verdict,
              "recording_bytes_per_hour": per_hour, "samples": samples,
              "fly_report": {k: v for k, v in report.items() if k != "resources"}}
    (out / "soak.json").write_text(json.dumps(result, indent=2) + "\n")
    if plot(samples, f"soak: {args.tracker}, {args.scenario} seed {args.seed}; {cpu}", out / "soak.png"):
        print(f"plot: {out / 'soak.png'}")
    print(f"json: {out / 'soak.json'}")
    return 0 if verdict["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
