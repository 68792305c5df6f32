"""`statrack missions`: the mission scorecard. One `statrack fly --sim` mission per seed, in
lockstep by default (so each row is reproducible and the machine's load does not enter it), in
parallel where cores allow, then a table, a JSON report with the aggregate, and a plot."""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from .common import CommandError, parse_seeds

log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("missions", help="the mission scorecard: one simulated mission per seed, in lockstep",
                       description="Flies `statrack fly --sim` once per seed and scores each flight against the "
                                   "simulator's truth: in view, distance RMS, tracker IoU, frames without the target, "
                                   "end state, and the first loss with its cause. A mission succeeds with the target "
                                   "in view in at least 95%% of frames and no safety return or landing. Writes "
                                   "scorecard.md, .csv, .json and .png under --out, and each mission's report "
                                   "under --out/seed_N/.")
    p.add_argument("--scenario", choices=["demo", "random"], default="demo")
    p.add_argument("--seeds", default="0-19", help="seed range A-B (inclusive) or a comma-separated list")
    p.add_argument("--tracker", default="demo", help="as statrack fly's --tracker (demo, truth, a checkpoint, ...)")
    p.add_argument("--seconds", type=float, default=120.0, help="follow time of each mission")
    p.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4")
    p.add_argument("--link", choices=["pymavlink", "mavsdk"], default="pymavlink")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", default=True,
                      help="simulated time in lockstep with the companion (the default)")
    mode.add_argument("--real-time", dest="lockstep", action="store_false",
                      help="fly on the wall clock instead (outcomes then depend on the machine's load)")
    p.add_argument("--sim-latency-ms", type=float, help="as statrack fly's (lockstep only)")
    p.add_argument("--workers", type=int,
                   help="missions flown at once (default: the CPU count for --tracker truth, half of it for "
                        "a tracker that computes; each gets one torch thread when more than one run)")
    p.add_argument("--fly-arg", action="append", default=[], metavar="ARG",
                   help="one more argument for every statrack fly, e.g. --fly-arg=--filter "
                        "--fly-arg=box_gate_mahalanobis=6 (repeatable)")
    p.add_argument("--resume", action="store_true",
                   help="lockstep only: keep each seed whose report an earlier run with the same settings left "
                        "under --out (a lockstep mission is the same on every run), fly the others")
    p.add_argument("--record", action="store_true", help="record every mission (MCAP under --out/seed_N/)")
    p.add_argument("--out", default="runs/missions", help="output folder")
    p.add_argument("--json", action="store_true", help="print the JSON report")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(run=run)


def _workers(args: argparse.Namespace) -> int:
    if args.workers is not None:
        if args.workers < 1:
            raise CommandError(f"--workers must be at least 1, got {args.workers}")
        return args.workers
    cpus = os.cpu_count() or 1
    return cpus if args.tracker == "truth" else max(1, cpus // 2)


def fly_command(args: argparse.Namespace, seed: int, folder: Path, threads: int) -> list[str]:
    cmd = [sys.executable, "-m", "companion.cli", "--log-level", "WARNING", "fly", "--sim",
           "--scenario", args.scenario, "--tracker", args.tracker, "--seed", str(seed), "--seconds", str(args.seconds),
           "--autopilot", args.autopilot, "--link", args.link, "--threads", str(threads),
           "--report", str(folder / "report.json")]
    if args.lockstep:
        cmd.append("--lockstep")
        if args.sim_latency_ms is not None:
            cmd += ["--sim-latency-ms", str(args.sim_latency_ms)]
    cmd += ["--record", str(folder / "flight.mcap")] if args.record else ["--no-record"]
    return cmd + list(args.fly_arg)


def _reusable(args: argparse.Namespace, seed: int, folder: Path) -> dict | None:
    """An earlier lockstep mission's report for this seed and these settings, if there is one."""
    report_path, command_path = folder / "report.json", folder / "command.json"
    if not report_path.is_file():
        return None
    try:
        report = json.loads(report_path.read_text())
        command = json.loads(command_path.read_text()) if command_path.is_file() else None
    except (OSError, ValueError):
        return None
    wanted = {"seed": seed, "tracker_spec": args.tracker, "autopilot": args.autopilot, "link": args.link,
              "lockstep": True, "seconds": args.seconds}
    found = {"seed": report.get("seed"), "tracker_spec": (command or {}).get("tracker", args.tracker),
             "autopilot": report.get("autopilot"), "link": report.get("link"), "lockstep": report.get("lockstep"),
             "seconds": report.get("config", {}).get("seconds")}
    if found != wanted or (command is not None and command.get("argv") != _comparable(fly_command(args, seed,
                                                                                                  folder, 1))):
        return None
    return report


def _comparable(cmd: list[str]) -> list[str]:
    """A fly command without what does not change the flight (the thread count, in lockstep)."""
    out, skip = [], False
    for word in cmd[1:]:
        if skip:
            skip = False
            continue
        if word == "--threads":
            skip = True
            continue
        out.append(word)
    return out


def run(args: argparse.Namespace) -> int:
    from companion.scorecard import failed_row, row_from_report, write_outputs

    if args.resume and not args.lockstep:
        raise CommandError("--resume needs lockstep: a real-time mission is not the same on a rerun")

    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if not seeds:
        raise CommandError("--seeds names no seed")
    if args.seconds <= 0:
        raise CommandError("--seconds must be positive")
    if args.sim_latency_ms is not None and not args.lockstep:
        raise CommandError("--sim-latency-ms needs lockstep (drop --real-time)")
    workers = min(_workers(args), len(seeds))
    threads = 1 if workers > 1 else max(1, (os.cpu_count() or 1) - 1)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(f"cannot create the output folder {out}: {exc}") from None
    log.info("%d missions (%s scenario, %s, %g s each, %s), %d at a time", len(seeds), args.scenario, args.tracker,
             args.seconds, "lockstep" if args.lockstep else "real time", workers)

    def fly_one(seed: int):
        folder = out / f"seed_{seed}"
        folder.mkdir(parents=True, exist_ok=True)
        if args.resume and (kept := _reusable(args, seed, folder)) is not None:
            log.info("seed %d: kept the earlier lockstep mission's report", seed)
            return row_from_report(seed, kept)
        cmd = fly_command(args, seed, folder, threads)
        (folder / "command.json").write_text(json.dumps({"argv": _comparable(cmd), "tracker": args.tracker}) + "\n")
        with open(folder / "fly.log", "w") as log_file:
            proc = subprocess.run(cmd, stdout=log_file, stderr=subprocess.STDOUT)
        report_path = folder / "report.json"
        if not report_path.is_file():
            return failed_row(seed, f"statrack fly exited with {proc.returncode} and wrote no report "
                                    f"(see {folder / 'fly.log'})")
        return row_from_report(seed, json.loads(report_path.read_text()))

    from tqdm import tqdm

    rows = []
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(fly_one, seed): seed for seed in seeds}
        bar = tqdm(total=len(seeds), unit="mission", disable=args.no_progress, desc="missions")
        for future in as_completed(futures):
            row = future.result()
            rows.append(row)
            bar.set_postfix_str(f"seed {row.seed}: {row.in_view_pct if row.in_view_pct is not None else '-'}% "
                                f"{'ok' if row.succeeded else 'FAILED'}")
            bar.update(1)
        bar.close()
    rows.sort(key=lambda r: r.seed)
    settings = {"scenario": args.scenario, "seeds": seeds, "tracker": args.tracker, "seconds": args.seconds,
                "autopilot": args.autopilot, "link": args.link, "lockstep": args.lockstep,
                "sim_latency_ms": args.sim_latency_ms, "fly_args": list(args.fly_arg), "workers": workers,
                "title": f"{args.tracker}, {args.scenario} scenario, {args.autopilot}/{args.link}, "
                         f"{'lockstep' if args.lockstep else 'real time'}"}
    report = write_outputs(out, rows, settings)
    print((out / "scorecard.md").read_text(), end="")
    print(f"scorecard: {out / 'scorecard.md'}, {out / 'scorecard.json'}, {out / 'scorecard.png'}")
    if args.json:
        print(json.dumps(report, indent=2))
    return 0
