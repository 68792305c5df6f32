"""The `statrack` command. Subcommands live in companion/commands/, one module each, and import
their heavy dependencies (torch, training/) only when they run."""

from __future__ import annotations

import argparse
import logging
import signal
import sys

from tracker.errors import StatrackError

from .commands import bench, demo, energy, eval as eval_command, export, faults, fly, missions, probe, replay, sim, train

SUBCOMMANDS = (fly, missions, faults, replay, sim, demo, train, eval_command, probe, energy, bench, export)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="statrack", description="Visual follow-me for drones with the fully "
                                     "spiking STATrack tracker.")
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as Ctrl-C is, so that a flight ends the way an
    interrupted one does (the vehicle told to hold, the simulator and the recording closed)
    instead of the process vanishing with a vehicle in the follow mode and a simulator orphaned."""


def _terminate(signum: int, _frame) -> None:
    raise Terminated(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level), format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    signal.signal(signal.SIGTERM, _terminate)  # `statrack sim` installs its own in its place
    try:
        return int(args.run(args) or 0)
    except StatrackError as exc:
        print(f"statrack {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Terminated:
        print(f"statrack {args.command}: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"statrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
