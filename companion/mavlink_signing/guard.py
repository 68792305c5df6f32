"""MAVLink 2 signing on a pymavlink connection: pymavlink's own signing, plus what it leaves out.

pymavlink (`mavfile.setup_signing`, `MAVLink.check_signature`; read in 2.4.50) signs what it
sends, checks the signature of what it receives, keeps the newest timestamp of each
(link id, system, component) stream, rejects a timestamp that does not increase on its stream,
and rejects a new stream more than one minute behind its own timestamp: the rules of the
MAVLink signing spec. What it leaves out, added by `SignatureGuard`:

1. It records a stream's timestamp *before* it compares the signature. One forged packet (no key
   needed) with a far-future timestamp and a peer's (link id, system, component) would make every
   later genuine packet of that peer look replayed. Here the signature is checked first; the
   stream rules and pymavlink's bookkeeping run only for packets signed with the key.
2. Its own timestamp moves only by one per packet sent and up to the newest one accepted, so on
   a quiet link it falls behind real time and the one-minute window for a new stream is measured
   from further and further back. Here it follows the system clock (10 us units since
   2015-01-01, as the spec defines it) before every check and every send, never going back.
3. Packing (which signs and advances the timestamp) and writing are not thread safe: two threads
   sending at once can sign with the same timestamp, or write out of order, and the receiver
   drops the later one as replayed. Sends go through one lock here.
4. It is silent about what it rejects. Here rejections are counted by reason and logged, at most
   once per `log_interval_s`, with the count since the last report.

Unsigned packets: none are accepted unless named in `SigningConfig.accept_unsigned`. The spec
allows a receiver to accept some unsigned messages (ArduPilot accepts RADIO_STATUS, from radios
that cannot sign); nothing here needs any, and a message that commands anything must never be
on that list.
"""

from __future__ import annotations

import hashlib
import logging
import math
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

from .keys import KEY_BYTES

log = logging.getLogger(__name__)

EPOCH_2015_S = 1_420_070_400  # the signing timestamp counts from 2015-01-01 00:00 UTC
TICKS_PER_S = 100_000  # in units of 10 us
NEW_STREAM_WINDOW = 60 * TICKS_PER_S  # a new stream may start at most one minute behind us
SIGNATURE_BLOCK = 13  # link id (1), timestamp (6), signature (6)
REASONS = ("unsigned", "bad_signature", "replayed", "too_old")


def signing_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of a moment (default: now) of the system clock."""
    unix_s = time.time() if unix_s is None else unix_s
    return int(max(unix_s - EPOCH_2015_S, 0.0) * TICKS_PER_S)


def packet_timestamp(msgbuf: bytes | bytearray) -> tuple[int, int]:
    """(link id, timestamp) of a signed MAVLink 2 packet, from its signature block."""
    low, high = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
    return msgbuf[-SIGNATURE_BLOCK], low + (high << 32)


@dataclass(frozen=True)
class SigningConfig:
    """Signing for one program's MAVLink connections: the shared secret, and the message names
    (e.g. "RADIO_STATUS") accepted without a valid signature (default: none)."""

    key: bytes
    accept_unsigned: frozenset[str] = frozenset()
    log_interval_s: float = 10.0  # at most one log line of rejections per interval

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes) or len(self.key) != KEY_BYTES:
            raise ValueError(f"a MAVLink signing key is {KEY_BYTES} bytes")

    def __repr__(self) -> str:  # never the key itself, in a log or a traceback
        return f"SigningConfig(key=<{KEY_BYTES} bytes>, accept_unsigned={sorted(self.accept_unsigned)})"


class SignatureGuard:
    """Signing on one pymavlink `mavfile` (see the module docstring). Counts: `rejected` by
    reason, `accepted_unsigned`; pymavlink's own counters stay in `conn.mav.signing`."""

    def __init__(self, conn: Any, config: SigningConfig, label: str, link_id: int | None = None) -> None:
        if getattr(conn, "WIRE_PROTOCOL_VERSION", "2.0") != "2.0":
            # mavutil replaces its MAVLink object when it switches to MAVLink 2 later, which would
            # drop the signing set up here: MAVLINK20=1 must be set before pymavlink is imported
            raise ValueError(f"{label}: MAVLink signing needs a MAVLink 2 connection")
        self.conn, self.config, self.label = conn, config, label
        self.mav = conn.mav
        self.rejected: dict[str, int] = dict.fromkeys(REASONS, 0)
        self.accepted_unsigned = 0
        self._lock = threading.RLock()
        self._failure: str | None = None  # why the signature check just failed, for the callback
        self._unreported: dict[str, int] = dict.fromkeys(REASONS, 0)
        self._next_log = -math.inf
        self._names = getattr(sys.modules.get(type(self.mav).__module__), "mavlink_map", {})
        conn.setup_signing(config.key, sign_outgoing=True, allow_unsigned_callback=self._allow_unsigned,
                           initial_timestamp=signing_timestamp(), link_id=link_id)
        self._pymavlink_check = self.mav.check_signature
        self._pymavlink_send = self.mav.send
        self.mav.check_signature = self._check_signature  # what MAVLink.decode calls
        self.mav.send = self._send  # what every *_send method calls

    @property
    def link_id(self) -> int:
        return int(self.mav.signing.link_id)

    def _follow_clock(self) -> None:
        signing = self.mav.signing
        now = signing_timestamp()
        if now > signing.timestamp:
            signing.timestamp = now

    def _send(self, mavmsg: Any, force_mavlink1: bool = False) -> None:
        with self._lock:  # sign and write in timestamp order, one thread at a time
            self._follow_clock()
            self._pymavlink_send(mavmsg, force_mavlink1=force_mavlink1)

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        with self._lock:
            self._follow_clock()
            signing = self.mav.signing
            digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
            if digest != bytes(msgbuf[-6:]):
                self._failure = "bad_signature"  # another key, or a forgery: no state changes
                return False
            link_id, stamp = packet_timestamp(msgbuf)
            last = signing.stream_timestamps.get((link_id, src_system, src_component))
            if last is not None and stamp <= last:
                self._failure = "replayed"
                return False
            if last is None and stamp + NEW_STREAM_WINDOW < signing.timestamp:
                self._failure = "too_old"
                return False
            # pymavlink's own check: the same rules (they pass), then its bookkeeping: the stream's
            # newest timestamp, and ours moved up to it
            return self._pymavlink_check(msgbuf, src_system, src_component)

    def _allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        """pymavlink's callback for a packet without a valid signature: accepted only if named in
        `accept_unsigned`; else counted, and logged now and then."""
        with self._lock:
            failure, self._failure = self._failure, None
            entry = self._names.get(msg_id)
            name = getattr(entry, "msgname", None) or getattr(entry, "name", None) or f"message {msg_id}"
            if name in self.config.accept_unsigned:
                self.accepted_unsigned += 1
                return True
            self._reject(failure or "unsigned", name)
            return False

    def _reject(self, reason: str, name: str) -> None:
        self.rejected[reason] += 1
        self._unreported[reason] += 1
        now = time.monotonic()
        if now < self._next_log:
            return
        first = self._next_log == -math.inf
        self._next_log = now + self.config.log_interval_s
        counts = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in self._unreported.items() if v)
        total = sum(self.rejected.values())
        if first:
            log.warning("%s: rejected a packet (%s, %s): with signing on only packets signed with the key, with "
                        "a newer timestamp, are accepted (rejections are logged at most every %g s)", self.label,
                        reason.replace("_", " "), name, self.config.log_interval_s)
        else:
            log.warning("%s: rejected %d packet(s) since the last report (%s; the last %s); %d in all", self.label,
                        sum(self._unreported.values()), counts, name, total)
        self._unreported = dict.fromkeys(REASONS, 0)

    def counts(self) -> dict:
        """What the guard let through and turned away, for a run's report."""
        with self._lock:
            return {"rejected": {k: v for k, v in self.rejected.items() if v},
                    "rejected_total": sum(self.rejected.values()), "accepted_unsigned": self.accepted_unsigned}

    def log_summary(self) -> None:
        """One line with every rejection, for the end of a run (nothing when there were none)."""
        with self._lock:
            if any(self.rejected.values()):
                log.info("%s: signing rejected %d packet(s) in all (%s)", self.label, sum(self.rejected.values()),
                         ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in self.rejected.items() if v))


def enable_signing(conn: Any, config: SigningConfig | None, label: str,
                   link_id: int | None = None) -> SignatureGuard | None:
    """Sign everything `conn` sends and accept only signed packets, as `config` says; None (and
    the connection as it was) without a config. `link_id` None: pymavlink's own numbering."""
    if config is None:
        return None
    guard = SignatureGuard(conn, config, label, link_id=link_id)
    log.debug("%s: MAVLink signing on (link id %d)", label, guard.link_id)
    return guard
