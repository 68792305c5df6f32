"""`statrack sim`: the embedded PX4/ArduPilot simulator on its own, for a ground station or tests;
and the one way to start it as a child process, which `statrack fly --sim` and the tests use."""

from __future__ import annotations

import argparse
import logging
import socket
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from sim_bridge.boot_times import describe as describe_boot_times

from .common import CommandError
from .signing import add_signing_argument, signing_from_args

log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="run the embedded MAVLink autopilot simulator",
                       description="A multicopter that speaks MAVLink like PX4 SITL (default: sends to UDP "
                                   "127.0.0.1:14540) or ArduPilot SITL (default: serves TCP 5760). Connect QGroundControl, "
                                   "MAVSDK or pymavlink to it. Ctrl-C stops it.")
    p.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4")
    p.add_argument("--mavlink", action="append", metavar="URL",
                   help="pymavlink URL, repeatable: udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT "
                        "(default: udpout:127.0.0.1:14540 for px4, tcpin:0.0.0.0:5760 for ardupilot)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--lockstep", action="store_true",
                   help="advance simulated time only as far as the lockstep clients allow (SYSTEM_TIME "
                        "both ways on their links; statrack fly --lockstep is such a client): "
                        "reproducible from a seed and as fast as the client; --speed does not apply")
    p.add_argument("--lockstep-timeout", type=float, default=60.0, metavar="SECONDS",
                   help="with --lockstep: a client silent this many wall seconds is no longer waited for (one "
                        "that left must not hold simulated time for ever); its next allowance takes it back")
    p.add_argument("--lockstep-clients", type=int, default=1, metavar="N",
                   help="with --lockstep: simulated time starts once N links have sent their first allowance "
                        "(2 for a statrack fly --lockstep with a camera link: its vehicle and camera links), so "
                        "that a link which hears the simulator late joins at the same simulated time on every run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--boot-time", type=float,
                   help=f"simulated seconds until armable (default {describe_boot_times()})")
    p.add_argument("--wind", default="0,0,0", help="wind north,east,down in m/s")
    p.add_argument("--home", help="lat,lon,alt of home (default: the SITL's)")
    p.add_argument("--setpoint-log", metavar="PATH",
                   help="write every velocity setpoint the simulator receives as a JSON line (time, link, frame, "
                        "velocity, yaw rate, accepted): what arrived at the autopilot, for checking a companion")
    p.add_argument("--gimbal", action="store_true",
                   help="the vehicle carries a stabilised camera gimbal (roll and pitch held relative to the horizon, "
                        "yaw following the vehicle) and reports it: GIMBAL_DEVICE_ATTITUDE_STATUS (px4), MOUNT_STATUS "
                        "(ardupilot); the camera bridge renders from it")
    p.add_argument("--gimbal-pitch", type=float, metavar="DEG",
                   help="with --gimbal: the pitch it holds, negative below the horizon (default -45, the camera's "
                        "mount pitch); MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW changes it in flight")
    p.add_argument("--ready-file", metavar="PATH",
                   help="write this file once every link is open (TCP servers listening): for a script or "
                        "service that starts the simulator and must wait for it")
    add_signing_argument(p, "every --mavlink link")
    p.set_defaults(run=run)


def _floats(text: str, n: int, name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise CommandError(f"{name} must be {n} comma-separated numbers, got {text!r}") from None
    if len(values) != n:
        raise CommandError(f"{name} must be {n} comma-separated numbers, got {text!r}")
    return values


def run(args: argparse.Namespace) -> int:
    from sim_bridge.vehicle_sim import SimConfig, main

    if args.speed <= 0:
        raise CommandError("--speed must be positive")
    signing = signing_from_args(args)  # a bad key file is refused before any link opens
    gimbal = _gimbal_config(args)
    if not args.lockstep_timeout > 0:
        raise CommandError(f"--lockstep-timeout must be a positive number of seconds, got {args.lockstep_timeout:g}")
    links = len(args.mavlink or [None])  # without --mavlink: the personality's one default link
    if not 1 <= args.lockstep_clients <= links:
        raise CommandError(f"--lockstep-clients must be between 1 and the number of --mavlink links ({links}), "
                           f"got {args.lockstep_clients}")
    for url in args.mavlink or []:
        if not url.startswith(("udpout:", "udpin:", "tcpin:", "tcp:", "udp:")):
            raise CommandError(f"unsupported MAVLink URL {url!r}; use udpout:HOST:PORT, udpin:HOST:PORT or "
                               "tcpin:HOST:PORT")
    config = SimConfig(autopilot=args.autopilot, urls=args.mavlink or [], speed=args.speed, seed=args.seed,
                       lockstep=args.lockstep, lockstep_silence_s=args.lockstep_timeout,
                       lockstep_clients=args.lockstep_clients,
                       setpoint_log=args.setpoint_log,
                       boot_time_s=args.boot_time, wind_ned=_floats(args.wind, 3, "--wind"),
                       home=_floats(args.home, 3, "--home") if args.home else None, signing=signing,
                       gimbal=gimbal)
    return main(config, ready_file=args.ready_file)


def _gimbal_config(args: argparse.Namespace):
    """--gimbal [--gimbal-pitch DEG] as the simulator's GimbalConfig, None without --gimbal."""
    from sim_bridge.gimbal import GimbalConfig

    if not args.gimbal:
        if args.gimbal_pitch is not None:
            raise CommandError("--gimbal-pitch needs --gimbal")
        return None
    try:
        return GimbalConfig() if args.gimbal_pitch is None else GimbalConfig(pitch_deg=args.gimbal_pitch)
    except ValueError as exc:
        raise CommandError(f"--gimbal-pitch: {exc}") from None


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port no one holds now (UDP by default), for a link to a simulator."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_links(autopilot: str, count: int) -> tuple[list[str], list[str]]:
    """`count` MAVLink links to a simulator on loopback: (the URLs the simulator opens, the URLs
    its clients connect to, link by link). The PX4 simulator sends UDP to its clients' ports and
    the ArduPilot one serves TCP, as PX4 and ArduPilot SITL do."""
    if autopilot == "px4":
        ports = [free_port(socket.SOCK_DGRAM) for _ in range(count)]
        return [f"udpout:127.0.0.1:{p}" for p in ports], [f"udpin:127.0.0.1:{p}" for p in ports]
    ports = [free_port(socket.SOCK_STREAM) for _ in range(count)]
    return [f"tcpin:127.0.0.1:{p}" for p in ports], [f"tcp:127.0.0.1:{p}" for p in ports]


def start_simulator(autopilot: str, urls: Sequence[str], extra: Sequence[str] = (), log_path: Path | None = None,
                    log_level: str | None = None, ready_timeout_s: float = 60.0) -> subprocess.Popen:
    """`statrack sim` as a child process, with one --mavlink link per URL and `extra` arguments,
    returned once all its links are open (servers listening), so a client may connect at once.

    Its output goes to `log_path` when given (else to ours). A simulator that exits before it is
    up is a CommandError with its exit status, not a connection timeout later; one that is not up
    within `ready_timeout_s` (a slow, busy machine may take seconds to import) is stopped and an
    error too."""
    ready = Path(tempfile.mkdtemp(prefix="statrack-sim-")) / "ready"
    cmd = [sys.executable, "-m", "companion.cli"]
    if log_level:
        cmd += ["--log-level", log_level]
    cmd += ["sim", "--autopilot", autopilot]
    for url in urls:
        cmd += ["--mavlink", url]
    cmd += list(extra) + ["--ready-file", str(ready)]
    if log_path is None:
        proc = subprocess.Popen(cmd)
    else:
        with open(log_path, "w") as out:  # the child keeps its own descriptor
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    log.debug("simulator pid %d: %s", proc.pid, " ".join(cmd))
    try:
        deadline = time.monotonic() + ready_timeout_s
        while not ready.exists():
            code = proc.poll()
            if code is not None:
                raise CommandError(f"the simulator exited at once with status {code}")
            if time.monotonic() > deadline:
                stop_simulator(proc)
                raise CommandError(f"the simulator did not open its links within {ready_timeout_s:.0f} s")
            time.sleep(0.02)  # polled: start-up takes from a fraction of a second to several on a busy machine
    finally:
        shutil.rmtree(ready.parent, ignore_errors=True)
    return proc


def stop_simulator(proc: subprocess.Popen, timeout_s: float = 10.0) -> int | None:
    """End the simulator with SIGTERM, as Ctrl-C or a service manager would; its exit status, or
    None when it did not end within `timeout_s` and had to be killed."""
    proc.terminate()
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        log.warning("the simulator (pid %d) did not stop on SIGTERM within %.0f s: killing it", proc.pid, timeout_s)
        proc.kill()
        proc.wait()
        return None
