"""`statrack sim`: the embedded PX4/ArduPilot simulator on its own, for a ground station or tests."""

from __future__ import annotations

import argparse

from .common import CommandError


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
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--boot-time", type=float, help="simulated seconds until armable (default px4 5, ardupilot 40)")
    p.add_argument("--wind", default="0,0,0", help="wind north,east,down in m/s")
    p.add_argument("--home", help="lat,lon,alt of home (default: the SITL's)")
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
    for url in args.mavlink or []:
        if not url.startswith(("udpout:", "udpin:", "tcpin:", "tcp:", "udp:")):
            raise CommandError(f"unsupported MAVLink URL {url!r}; use udpout:HOST:PORT, udpin:HOST:PORT or "
                               "tcpin:HOST:PORT")
    config = SimConfig(autopilot=args.autopilot, urls=args.mavlink or [], speed=args.speed, seed=args.seed,
                       boot_time_s=args.boot_time, wind_ned=_floats(args.wind, 3, "--wind"),
                       home=_floats(args.home, 3, "--home") if args.home else None)
    return main(config)
