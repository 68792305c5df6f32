"""MAVLink 2 signing keys from a key file.

A key file holds one line: the 32-byte secret as 64 hex digits, or else a passphrase, which
becomes the key as its SHA-256 digest. The digest is what MAVProxy's `signing setup PASSPHRASE`
sends to the vehicle (SHA-256 of the passphrase's ASCII bytes), so the same passphrase in a
file here and typed into MAVProxy gives the same key. A line of exactly 64 hex digits is always
read as the key itself, never as a passphrase.

Every way a file can be unusable (missing, a folder, unreadable, empty, not text, more than one
line) is a `SigningKeyError` naming the file, so a command line can refuse it in one sentence
before anything connects.
"""

from __future__ import annotations

import hashlib
import logging
import string
from pathlib import Path

log = logging.getLogger(__name__)

KEY_BYTES = 32
HEX_DIGITS = 2 * KEY_BYTES


class SigningKeyError(ValueError):
    """A key file that gives no usable key."""


def passphrase_key(passphrase: str) -> bytes:
    """The key MAVProxy's `signing setup` derives from a passphrase: SHA-256 of its bytes (UTF-8,
    which is ASCII for every passphrase MAVProxy accepts)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def _is_hex(text: str) -> bool:
    return bool(text) and all(c in string.hexdigits for c in text)


def key_from_text(text: str, where: str = "the key") -> bytes:
    """The key a key file's text stands for (see the module's docstring)."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    if not lines:
        raise SigningKeyError(f"{where} is empty: it must hold the 32-byte key as {HEX_DIGITS} hex digits, "
                              "or a passphrase")
    if len(lines) > 1:
        raise SigningKeyError(f"{where} holds {len(lines)} lines: it must hold one, the key as {HEX_DIGITS} "
                              "hex digits or a passphrase")
    line = lines[0]
    if len(line) == HEX_DIGITS and _is_hex(line):
        return bytes.fromhex(line)
    digits = line[2:] if line[:2].lower() == "0x" else line
    if _is_hex(digits):  # most likely a mistyped hex key: say what it becomes
        shape = "starts with 0x" if digits is not line else f"has {len(digits)} hex digits, not {HEX_DIGITS}"
        log.warning("%s %s: it is used as a passphrase (its SHA-256 is the key)", where, shape)
    else:
        log.info("%s holds a passphrase: its SHA-256 is the key, as MAVProxy's `signing setup` makes it", where)
    return passphrase_key(line)


def load_key(path: str | Path) -> bytes:
    """The 32-byte signing key in the file at `path`; SigningKeyError if there is none."""
    p = Path(path)
    where = f"signing key file {str(path)!r}"
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise SigningKeyError(f"{where}: no such file") from None
    except IsADirectoryError:
        raise SigningKeyError(f"{where} is a folder, not a file") from None
    except OSError as exc:  # permissions, a device that fails
        raise SigningKeyError(f"{where} cannot be read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise SigningKeyError(f"{where} is not text: it must hold the key as {HEX_DIGITS} hex digits, "
                              "or a passphrase") from None
    return key_from_text(text, where)
