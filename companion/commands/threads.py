"""The `--threads N` option of the commands that run a tracker (fly, eval, replay, bench): one
wording, one default (tracker.threads.default_threads) and one error for a bad count."""

from __future__ import annotations

import argparse

from tracker.threads import check_threads, default_threads, set_torch_threads

from .common import CommandError

DEFAULT_RULE = "one less than the CPU count, at least 1"


def add_threads_argument(parser: argparse.ArgumentParser, why: str = "", extra: str = "") -> None:
    """Add --threads to `parser`. `why` says why this command leaves a core free; `extra` what
    else the count means for it (e.g. how eval splits it among workers)."""
    text = f"torch threads for the tracker (default: {DEFAULT_RULE}, so {default_threads()} on this machine"
    text += f"; {why})" if why else ")"
    if extra:
        text += f"; {extra}"
    parser.add_argument("--threads", type=int, default=None, metavar="N", help=text)


def requested_threads(args: argparse.Namespace) -> int:
    """The thread count a command runs with: --threads, else the default rule. CommandError
    (one line, exit status 2) for a count below 1."""
    threads = args.threads if args.threads is not None else default_threads()
    try:
        return check_threads(threads)
    except ValueError as exc:
        raise CommandError(str(exc)) from None


def apply_threads(args: argparse.Namespace) -> int:
    """`requested_threads(args)`, set as this process's torch threads (before any tracker is
    built); returns the count for the command's report."""
    return set_torch_threads(requested_threads(args))
