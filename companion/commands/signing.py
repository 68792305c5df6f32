"""`--signing-key FILE` for the commands that open MAVLink links (`statrack fly`, `statrack sim`):
the option, and the key file read into a `SigningConfig` before anything connects, so that a bad
file is one line and exit status 2 and nothing has been sent unsigned."""

from __future__ import annotations

import argparse

from ..mavlink_signing import SigningConfig, SigningKeyError, load_key

from .common import CommandError

OPTION = "--signing-key"


def add_signing_argument(parser: argparse.ArgumentParser, links: str) -> None:
    parser.add_argument(OPTION, metavar="FILE",
                        help=f"MAVLink 2 signing on {links}: sign every packet sent and accept only packets signed "
                             "with this key, with a newer timestamp (replays are rejected). FILE holds the 32-byte "
                             "key as 64 hex digits, or a passphrase (its SHA-256 is the key, as MAVProxy's `signing "
                             "setup` makes it). See docs/flying.md: Signing")


def signing_from_args(args: argparse.Namespace) -> SigningConfig | None:
    """The signing of `--signing-key`, or None without it; a CommandError for a bad file."""
    path = getattr(args, "signing_key", None)
    if path is None:
        return None
    try:
        return SigningConfig(load_key(path))
    except SigningKeyError as exc:
        raise CommandError(f"{OPTION}: {exc}") from None
