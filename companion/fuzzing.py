"""Seeded MAVLink fuzzing of the companion's links and of the embedded simulator.

A companion on a drone reads whatever its serial port or UDP socket delivers: a radio's noise,
a half-written frame after a reset, a ground station with a bug, an autopilot that sends NaN
during an EKF reset. None of that may stop the link's receiver thread, put a non-finite number
where the geometry reads the vehicle's attitude and position, or make the ground-station
interface accept a box that is not inside the image. This module checks that with packets
built by pymavlink's own encoder and then mutated (bad CRCs, cuts, wrong lengths, unknown
message ids, MAVLink 1 framing, the signed flag without a signature, NaN/inf and out-of-range
fields, garbage between frames), sent over UDP to three targets:

- ``"link"``: a real `PymavlinkLink` on a loopback port; the fuzzer is its "autopilot" and
  sends telemetry (HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, SYS_STATUS,
  COMMAND_ACK, STATUSTEXT, ...) with mutated fields, so the link's state handling runs, not
  only its parser;
- ``"gcs"``: the same link with a `GroundStationInterface` attached (as `statrack fly` does),
  fed the camera-tracking commands (COMMAND_LONG / COMMAND_INT for component 191:
  CAMERA_TRACK_RECTANGLE, TRACK_POINT, STOP_TRACKING, REQUEST_MESSAGE) with random and
  non-finite parameters;
- ``"sim"``: `statrack sim` as its own process (`start_simulator`), fed the commands,
  setpoints and parameter traffic a ground station or companion sends it.

Reproducibility is the point of the design: packet `index` of seed `seed` is a pure function
of the two (`fuzz_packet`, numpy's default_rng seeded with both), so a failure prints its
seed, index and bytes and `fuzz_packet(seed, index, target)` rebuilds it. The link targets are
driven one packet at a time (the harness waits until the receiver thread has read the packet
and gone idle, through pymavlink's idle hooks), so every failure names the packet that caused
it. The simulator is another process: it is driven in batches closed by a TIMESYNC round trip,
so a failure there names its batch and, where the simulator's log says which message type it
was, the candidate packets of that type in the batch.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import struct
import tempfile
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402

log = logging.getLogger(__name__)
M = mavlink2

TARGETS = ("link", "gcs", "sim")
COMPANION_COMPONENT = 191  # the companion's MAVLink component id (PymavlinkLink's default)
IMAGE_SIZE = (640, 480)  # the camera the ground-station interface is told about in the harness
SYNC_TOKEN = 10 ** 15  # the simulator fuzzer's own TIMESYNC ts1 values start here (fuzzed ones are not near)

FLT_MAX = float(np.finfo(np.float32).max)
INT_RANGES = {"int8_t": (-2 ** 7, 2 ** 7 - 1), "uint8_t": (0, 2 ** 8 - 1), "int16_t": (-2 ** 15, 2 ** 15 - 1),
              "uint16_t": (0, 2 ** 16 - 1), "int32_t": (-2 ** 31, 2 ** 31 - 1), "uint32_t": (0, 2 ** 32 - 1),
              "int64_t": (-2 ** 63, 2 ** 63 - 1), "uint64_t": (0, 2 ** 64 - 1), "uint8_t_mavlink_version": (0, 255)}

# what each target is sent: (message name, weight); "ANY" draws any message of the dialect
LINK_MIX = (("HEARTBEAT", 12), ("ATTITUDE", 16), ("LOCAL_POSITION_NED", 14), ("GLOBAL_POSITION_INT", 8),
            ("SYS_STATUS", 6), ("COMMAND_ACK", 8), ("STATUSTEXT", 8), ("EXTENDED_SYS_STATE", 4),
            ("SYSTEM_TIME", 3), ("HIGH_LATENCY2", 2), ("PARAM_VALUE", 2), ("GPS_RAW_INT", 2),
            ("COMMAND_LONG", 3), ("ANY", 12))
GCS_MIX = (("COMMAND_LONG", 55), ("COMMAND_INT", 30), ("HEARTBEAT", 4), ("ATTITUDE", 3), ("ANY", 8))
SIM_MIX = (("COMMAND_LONG", 30), ("COMMAND_INT", 10), ("SET_POSITION_TARGET_LOCAL_NED", 14), ("SET_MODE", 5),
           ("RC_CHANNELS_OVERRIDE", 4), ("REQUEST_DATA_STREAM", 4), ("PARAM_REQUEST_LIST", 2),
           ("PARAM_REQUEST_READ", 3), ("PARAM_SET", 6), ("SYSTEM_TIME", 4), ("TIMESYNC", 3), ("HEARTBEAT", 5),
           ("ANY", 10))
MESSAGE_IDS = tuple(sorted(M.mavlink_map))
MIXES = {"link": LINK_MIX, "gcs": GCS_MIX, "sim": SIM_MIX}

# byte-level mutations after encoding, with weights; "valid" sends pymavlink's frame as it is
MUTATIONS = (("valid", 30), ("payload_bits", 12), ("bad_crc", 8), ("truncated", 8), ("wrong_length", 7),
             ("unknown_msgid", 5), ("short_payload", 5), ("signed_no_signature", 4), ("signed_fake_signature", 3),
             ("bad_incompat_flags", 3), ("garbage_between", 7), ("several_frames", 4), ("garbage", 4))

GCS_COMMANDS = (M.MAV_CMD_CAMERA_TRACK_RECTANGLE, M.MAV_CMD_CAMERA_TRACK_POINT, M.MAV_CMD_CAMERA_STOP_TRACKING,
                M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_CAMERA_INFORMATION)
SIM_COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_DO_SET_MODE,
                M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_LOITER_UNLIM,
                M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
                M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_SET_HOME)
SIM_PARAMS = (b"MPC_XY_VEL_MAX", b"MPC_Z_VEL_MAX_UP", b"MIS_TAKEOFF_ALT", b"COM_OF_LOSS_T", b"NAV_RCL_ACT",
              b"WPNAV_SPEED", b"SYSID_MYGCS", b"NO_SUCH_PARAM")


# -- the generator ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class FuzzPacket:
    """One datagram: its bytes and how they were made (for the failure message)."""
    seed: int
    index: int
    target: str
    data: bytes
    message: str  # the message type drawn, or "garbage"
    mutation: str
    mavlink1: bool

    def describe(self) -> str:
        return (f"seed {self.seed} index {self.index} ({self.target}: {self.message}, {self.mutation}"
                f"{', MAVLink 1' if self.mavlink1 else ''}) {self.data.hex()}")


_CUMULATIVE: dict[int, np.ndarray] = {}


def _choice(rng: np.random.Generator, table: Sequence[tuple[str, int]]) -> str:
    cum = _CUMULATIVE.get(id(table))
    if cum is None:
        cum = _CUMULATIVE[id(table)] = np.cumsum([w for _, w in table]) / sum(w for _, w in table)
    return table[min(int(np.searchsorted(cum, rng.random(), side="right")), len(table) - 1)][0]


def _pick(rng: np.random.Generator, options):
    """One of `options` as it is (numpy's choice would turn a mixed list into one dtype)."""
    return options[int(rng.integers(0, len(options)))]


def _float(rng: np.random.Generator, wild: bool, scale: float = 10.0) -> float:
    """A float32-packable value: plausible (normal) or one of the values that break arithmetic."""
    if not wild:
        return float(rng.normal() * scale)
    k = int(rng.integers(0, 12))
    if k < 7:
        return (math.nan, math.inf, -math.inf, -0.0, FLT_MAX, -FLT_MAX, 1e-40)[k]
    if k < 10:  # any bit pattern: NaN payloads, denormals, huge values
        return float(np.array([rng.integers(0, 2 ** 32)], dtype=np.uint32).view(np.float32)[0])
    return float(_pick(rng, (-1.0, 1.0)) * 10.0 ** rng.uniform(3, 38))


def _int(rng: np.random.Generator, kind: str, wild: bool) -> int:
    lo, hi = INT_RANGES[kind]
    if not wild:
        return int(rng.integers(max(lo, 0), min(hi, 255) + 1))
    k = int(rng.integers(0, 4))
    return (lo, hi, 0)[k] if k < 3 else int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 and
                                                                              hi > 2 ** 63 else np.int64))


def _chars(rng: np.random.Generator, length: int, wild: bool) -> bytes:
    n = int(rng.integers(0, length + 1))
    if wild:  # not ASCII, not UTF-8, embedded NULs
        return bytes(rng.integers(0, 256, size=n, dtype=np.uint8))
    return bytes(rng.integers(32, 127, size=n, dtype=np.uint8))


def _field(rng: np.random.Generator, kind: str, length: int, wild: bool):
    if kind == "char":
        return _chars(rng, max(length, 1), wild)
    if length:
        return [_field(rng, kind, 0, wild) for _ in range(length)]
    if kind in ("float", "double"):
        return _float(rng, wild)
    return _int(rng, kind, wild)


def _random_message(rng: np.random.Generator, cls, wild_share: float):
    """An instance of message class `cls` with every field drawn (each wild with `wild_share`)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    values = [_field(rng, kind, lengths.get(name, 0), bool(rng.random() < wild_share))
              for name, kind in zip(cls.fieldnames, cls.fieldtypes)]
    return cls(*values)


def _param(rng: np.random.Generator, lo: float = 0.0, hi: float = 1.0) -> float:
    """A command parameter: mostly in [lo, hi] (the interesting edges included), else anything."""
    k = rng.random()
    if k < 0.55:
        return float(rng.uniform(lo, hi))
    if k < 0.7:
        return float(_pick(rng, [lo, hi, (lo + hi) / 2, lo - 1e-6, hi + 1e-6, -0.01, 1.01]))
    return _float(rng, True)


def _command(rng: np.random.Generator, target: str, kind: str):
    """A COMMAND_LONG / COMMAND_INT for the companion (gcs) or the autopilot (sim)."""
    if target == "gcs":
        sysid = 1 if rng.random() < 0.8 else _int(rng, "uint8_t", True)
        comp = COMPANION_COMPONENT if rng.random() < 0.85 else _int(rng, "uint8_t", True)
        cmd = int(_pick(rng, GCS_COMMANDS)) if rng.random() < 0.9 else _int(rng, "uint16_t", True)
    else:
        sysid = 1 if rng.random() < 0.85 else _int(rng, "uint8_t", True)
        comp = 1 if rng.random() < 0.8 else int(_pick(rng, [0, COMPANION_COMPONENT, _int(rng, "uint8_t", True)]))
        cmd = int(_pick(rng, SIM_COMMANDS)) if rng.random() < 0.9 else _int(rng, "uint16_t", True)
    p = [_param(rng) for _ in range(7)]
    if cmd == M.MAV_CMD_CAMERA_TRACK_RECTANGLE and rng.random() < 0.5:  # well-ordered corners, often
        xs, ys = sorted(p[0:3:2]), sorted(p[1:4:2])
        p[0], p[2], p[1], p[3] = xs[0], xs[1], ys[0], ys[1]
    if cmd == M.MAV_CMD_CAMERA_TRACK_POINT:
        p[2] = _param(rng, -0.1, 2.0)  # the radius
    if cmd == M.MAV_CMD_REQUEST_MESSAGE:
        p[0] = float(_pick(rng, [M.MAVLINK_MSG_ID_CAMERA_INFORMATION, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                 _param(rng, 0, 500)]))
    if target == "sim":
        scales = {M.MAV_CMD_SET_MESSAGE_INTERVAL: (0, 400, -1, 1e6), M.MAV_CMD_NAV_TAKEOFF: (0, 0, 0, 0),
                  M.MAV_CMD_DO_SET_MODE: (0, 255, 0, 12)}
        if cmd in scales and rng.random() < 0.7:
            lo0, hi0, lo1, hi1 = scales[cmd]
            p[0], p[1] = float(rng.integers(lo0, hi0 + 1)), float(rng.uniform(lo1, hi1))
        if cmd == M.MAV_CMD_NAV_TAKEOFF and rng.random() < 0.7:
            p[6] = float(rng.uniform(400, 600))
    if kind == "COMMAND_LONG":
        return M.MAVLink_command_long_message(sysid, comp, cmd, _int(rng, "uint8_t", False), *p)
    x, y = (int(np.clip(v * 1e7, -2 ** 31, 2 ** 31 - 1)) if math.isfinite(v) else _int(rng, "int32_t", True)
            for v in (p[4], p[5]))
    return M.MAVLink_command_int_message(sysid, comp, _int(rng, "uint8_t", rng.random() < 0.2), cmd,
                                         _int(rng, "uint8_t", False), _int(rng, "uint8_t", False),
                                         p[0], p[1], p[2], p[3], x, y, p[6])


def _telemetry(rng: np.random.Generator, name: str, wild: float):
    """Telemetry as an autopilot sends it, with plausible values unless drawn wild."""
    w = lambda: bool(rng.random() < wild)  # noqa: E731
    f = lambda scale=10.0: _float(rng, w(), scale)  # noqa: E731
    if name == "HEARTBEAT":
        autopilot = int(_pick(rng, [M.MAV_AUTOPILOT_PX4, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_AUTOPILOT_INVALID,
                                    _int(rng, "uint8_t", True)]))
        custom = int(_pick(rng, [6 << 16, (4 << 16) | (3 << 24), 4, 17, _int(rng, "uint32_t", True)]))
        return M.MAVLink_heartbeat_message(_int(rng, "uint8_t", w()) if w() else M.MAV_TYPE_QUADROTOR, autopilot,
                                           _int(rng, "uint8_t", True), custom, _int(rng, "uint8_t", w()), 3)
    if name == "ATTITUDE":
        return M.MAVLink_attitude_message(_int(rng, "uint32_t", w()), f(1.0), f(0.5), f(3.0), f(), f(), f())
    if name == "LOCAL_POSITION_NED":
        return M.MAVLink_local_position_ned_message(_int(rng, "uint32_t", w()), f(50.0), f(50.0), f(20.0), f(5.0),
                                                    f(5.0), f(2.0))
    if name == "GLOBAL_POSITION_INT":
        return M.MAVLink_global_position_int_message(_int(rng, "uint32_t", w()), _int(rng, "int32_t", True),
                                                     _int(rng, "int32_t", True), _int(rng, "int32_t", True),
                                                     _int(rng, "int32_t", True), _int(rng, "int16_t", w()),
                                                     _int(rng, "int16_t", w()), _int(rng, "int16_t", w()),
                                                     _int(rng, "uint16_t", w()))
    if name == "COMMAND_ACK":
        comp = int(_pick(rng, [0, COMPANION_COMPONENT, _int(rng, "uint8_t", True)]))
        return M.MAVLink_command_ack_message(int(_pick(rng, [400, 176, 22, 511, _int(rng, "uint16_t", True)])),
                                             _int(rng, "uint8_t", w()), _int(rng, "uint8_t", w()),
                                             _int(rng, "int32_t", w()), 1, comp)
    if name == "STATUSTEXT":
        text = _chars(rng, 50, w())
        if rng.random() < 0.3:
            text = (b"PreArm: " + text)[:50]
        return M.MAVLink_statustext_message(_int(rng, "uint8_t", w()), text, _int(rng, "uint16_t", w()),
                                            _int(rng, "uint8_t", w()))
    if name == "COMMAND_LONG":
        return _command(rng, "gcs", name)
    return _random_message(rng, M.mavlink_map[getattr(M, f"MAVLINK_MSG_ID_{name}")], wild)


def _message(rng: np.random.Generator, target: str):
    """The message drawn for `target`, before any byte is mutated."""
    name = _choice(rng, MIXES[target])
    wild = float(_pick(rng, [0.0, 0.1, 0.5]))
    if name == "ANY":
        cls = M.mavlink_map[int(_pick(rng, MESSAGE_IDS))]
        return _random_message(rng, cls, max(wild, 0.1))
    if name in ("COMMAND_LONG", "COMMAND_INT") and target in ("gcs", "sim"):
        return _command(rng, target, name)
    if target == "link" or name in ("HEARTBEAT", "ATTITUDE"):
        return _telemetry(rng, name, wild)
    if name == "SET_POSITION_TARGET_LOCAL_NED":
        f = lambda s=5.0: _float(rng, bool(rng.random() < wild), s)  # noqa: E731
        mask = int(_pick(rng, [1479, 3527, 3576, 0, _int(rng, "uint16_t", True)]))
        frame = int(_pick(rng, [1, 8, 9, _int(rng, "uint8_t", True)]))
        return M.MAVLink_set_position_target_local_ned_message(_int(rng, "uint32_t", False), 1, 1, frame, mask,
                                                               f(50), f(50), f(20), f(), f(), f(), f(1), f(1), f(1),
                                                               f(3), f(1))
    if name == "PARAM_SET":
        value = _float(rng, bool(rng.random() < 0.5))
        return M.MAVLink_param_set_message(1, 1, _pick(rng, SIM_PARAMS), value, _int(rng, "uint8_t", False))
    if name == "PARAM_REQUEST_READ":
        return M.MAVLink_param_request_read_message(1, 1, _pick(rng, SIM_PARAMS),
                                                    int(_pick(rng, [-1, 0, 5, _int(rng, "int16_t", True)])))
    if name == "SYSTEM_TIME":
        return M.MAVLink_system_time_message(int(_pick(rng, [0, _int(rng, "uint64_t", True)])),
                                             _int(rng, "uint32_t", True))
    if name == "TIMESYNC":
        return M.MAVLink_timesync_message(int(_pick(rng, [0, _int(rng, "int64_t", True)])),
                                          _int(rng, "int64_t", True))
    cls = M.mavlink_map[getattr(M, f"MAVLINK_MSG_ID_{name}")]
    msg = _random_message(rng, cls, wild)
    if hasattr(msg, "target_system") and rng.random() < 0.8:
        msg.target_system = 1
    if hasattr(msg, "target_component") and rng.random() < 0.8:
        msg.target_component = 1
    return msg


def _source(rng: np.random.Generator, target: str) -> tuple[int, int]:
    if target == "link":  # mostly the autopilot the link listens to, so that its state handling runs
        return (1, 1) if rng.random() < 0.85 else (_int(rng, "uint8_t", True), _int(rng, "uint8_t", True))
    return (255, 190) if rng.random() < 0.8 else (_int(rng, "uint8_t", True), _int(rng, "uint8_t", True))


def _reframe(frame: bytearray, crc_extra: int) -> bytearray:
    """Recompute the CRC of a frame whose header or payload was changed (so that it still
    decodes), with pymavlink's x25crc and the message's CRC_EXTRA, as MAVLink defines it."""
    hlen = 10 if frame[0] == M.PROTOCOL_MARKER_V2 else 6
    end = hlen + frame[1]
    crc = x25crc(bytes(frame[1:end]))
    crc.accumulate(bytes([crc_extra & 0xFF]))
    frame[end:end + 2] = struct.pack("<H", crc.crc)
    return frame


def _encode(rng: np.random.Generator, target: str) -> tuple[bytearray, str, bool, int]:
    """A valid frame from pymavlink's encoder: (bytes, message name, MAVLink 1?, CRC_EXTRA)."""
    msg = _message(rng, target)
    enc = M.MAVLink(None, *_source(rng, target))
    enc.seq = int(rng.integers(0, 256))
    v1 = msg.get_msgId() < 256 and rng.random() < 0.2  # (msg.id may be a field: MCU_STATUS has one)
    data = bytearray(msg.pack(enc, force_mavlink1=v1))
    return data, msg.get_type(), v1, msg.crc_extra


def _garbage(rng: np.random.Generator, n: int) -> bytes:
    data = rng.integers(0, 256, size=n, dtype=np.uint8)
    markers = rng.random(n) < 0.05  # start markers in the noise, so frames are begun and abandoned
    data[markers] = np.where(rng.random(int(markers.sum())) < 0.5, M.PROTOCOL_MARKER_V1, M.PROTOCOL_MARKER_V2)
    return bytes(data)


def _mutate(rng: np.random.Generator, target: str, mutation: str) -> tuple[bytes, str, bool]:
    if mutation == "garbage":
        return _garbage(rng, int(rng.integers(1, 300))), "garbage", False
    frame, name, v1, crc_extra = _encode(rng, target)
    hlen = 6 if v1 else 10
    plen = frame[1]
    if mutation == "payload_bits" and plen:
        for _ in range(int(rng.integers(1, 9))):
            frame[hlen + int(rng.integers(0, plen))] ^= 1 << int(rng.integers(0, 8))
        _reframe(frame, crc_extra)
    elif mutation == "bad_crc":
        frame[-1 - int(rng.integers(0, 2))] ^= int(rng.integers(1, 256))
    elif mutation == "truncated":
        frame = frame[:int(rng.integers(1, len(frame)))]
    elif mutation == "wrong_length":
        frame[1] = int(rng.integers(0, 256))
        if rng.random() < 0.5 and frame[1] + hlen + 2 <= len(frame):
            _reframe(frame, crc_extra)  # a consistent CRC over the wrong length
    elif mutation == "unknown_msgid":
        ids = M.mavlink_map
        msgid = int(rng.integers(0, 256 if v1 else 2 ** 24))
        while msgid in ids:
            msgid = (msgid + 1) % (256 if v1 else 2 ** 24)
        if v1:
            frame[5] = msgid
        else:
            frame[7:10] = msgid.to_bytes(3, "little")
        _reframe(frame, int(rng.integers(0, 256)))
    elif mutation == "short_payload" and plen > 1:
        cut = int(rng.integers(1, plen))  # MAVLink 2 zero-extends a short payload: other values, valid frame
        frame = frame[:hlen + cut] + frame[hlen + plen:]
        frame[1] = cut
        _reframe(frame, crc_extra)
    elif mutation in ("signed_no_signature", "signed_fake_signature") and not v1:
        frame[2] |= M.MAVLINK_IFLAG_SIGNED
        _reframe(frame, crc_extra)
        if mutation == "signed_fake_signature":
            frame += bytes(rng.integers(0, 256, size=13, dtype=np.uint8))
    elif mutation == "bad_incompat_flags" and not v1:
        frame[2] |= int(rng.integers(1, 128)) << 1
        _reframe(frame, crc_extra)
    elif mutation == "garbage_between":
        frame = bytearray(_garbage(rng, int(rng.integers(0, 40)))) + frame + _garbage(rng, int(rng.integers(0, 40)))
    elif mutation == "several_frames":
        for _ in range(int(rng.integers(1, 4))):
            more, _, _, _ = _encode(rng, target)
            frame += _garbage(rng, int(rng.integers(0, 8))) + more
    return bytes(frame), name, v1


def fuzz_packet(seed: int, index: int, target: str = "link") -> FuzzPacket:
    """Packet `index` of `seed` for `target` ("link", "gcs" or "sim"): a pure function of the
    three, so that any failure can be rebuilt from the numbers it prints."""
    if target not in MIXES:
        raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
    rng = np.random.default_rng([seed, index, TARGETS.index(target)])
    mutation = _choice(rng, MUTATIONS)
    data, name, v1 = _mutate(rng, target, mutation)
    return FuzzPacket(seed, index, target, data, name, mutation, v1)


# -- results -----------------------------------------------------------------------------------------
@dataclass
class Failure:
    """One broken pass criterion, with what rebuilds it."""
    check: str
    seed: int
    index: int | None  # the packet that broke it; None: a check after the fuzz
    detail: str
    packet_hex: str = ""
    index_end: int | None = None  # the simulator: the end of the batch (exclusive) when the packet is not known
    group: str = ""  # what kind of this check it is (a field, a command, an exception), for the breakdown

    def __str__(self) -> str:
        where = (f"after the fuzz (seed {self.seed})" if self.index is None else
                 f"seed {self.seed} packets {self.index}..{self.index_end - 1}" if self.index_end is not None else
                 f"seed {self.seed} index {self.index}")
        packet = f" packet {self.packet_hex}" if self.packet_hex else ""
        return f"{self.check}: {where}: {self.detail}{packet}"


@dataclass
class FuzzReport:
    target: str
    seed: int
    start: int
    packets: int
    seconds: float = 0.0
    bytes_sent: int = 0
    decoded: dict[str, int] = field(default_factory=dict)  # what a mirror parser decoded from the datagrams
    mutations: dict[str, int] = field(default_factory=dict)
    failures: list[Failure] = field(default_factory=list)
    failure_counts: dict[str, int] = field(default_factory=dict)
    breakdown: dict[str, int] = field(default_factory=dict)  # "check: group" -> count, over all failures
    notes: list[str] = field(default_factory=list)

    max_kept = 10  # failures kept per check (all are counted)

    @property
    def passed(self) -> bool:
        return not self.failure_counts

    @property
    def packets_per_s(self) -> float:
        return self.packets / self.seconds if self.seconds > 0 else 0.0

    def new_failures(self, known: frozenset[str] | None = None) -> dict[str, int]:
        """The broken checks not among `known` (default: KNOWN_FINDINGS for this target)."""
        known = KNOWN_FINDINGS.get(self.target, frozenset()) if known is None else known
        return {check: n for check, n in self.failure_counts.items() if check not in known}

    def fail(self, failure: Failure) -> None:
        n = self.failure_counts.get(failure.check, 0)
        self.failure_counts[failure.check] = n + 1
        if failure.group:
            key = f"{failure.check}: {failure.group}"
            self.breakdown[key] = self.breakdown.get(key, 0) + 1
        if n < self.max_kept:
            self.failures.append(failure)
            log.debug("fuzz %s: %s", self.target, failure)

    def to_dict(self) -> dict:
        out = asdict(self)
        out.update(passed=self.passed, packets_per_s=round(self.packets_per_s, 1))
        out["failures"] = [dict(asdict(f), text=str(f)) for f in self.failures]
        return out

    def summary(self) -> str:
        head = (f"{self.target}: {self.packets} packets (seed {self.seed}, from {self.start}) in {self.seconds:.1f} s, "
                f"{self.packets_per_s:.0f} packets/s: {'PASS' if self.passed else 'FAIL'}")
        lines = [head] + [f"  {check}: {n}" for check, n in sorted(self.failure_counts.items())]
        lines += [f"    {n:6d}  {key}" for key, n in sorted(self.breakdown.items(), key=lambda kv: -kv[1])[:12]]
        shown: set[str] = set()
        for f in self.failures:
            if f.check not in shown:
                shown.add(f.check)
                lines.append(f"    first: {f}")
        return "\n".join(lines)


class _Collector(logging.Handler):
    """Warnings the companion logs while fuzzed (its receiver swallows a handler's exception
    with a warning: survived, but the message was not handled)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        # only the receiver's swallowed exceptions ("ignored <MSG>: <error>"); a warning that a
        # message was refused on purpose (implausible telemetry) is the link doing its job
        if record.getMessage().startswith("ignored "):
            self.records.append(record)


class _ThreadExceptions:
    """threading.excepthook while fuzzing: an exception that escapes any thread is recorded
    (and the previous hook still called), because a dead receiver thread is silent otherwise."""

    def __init__(self) -> None:
        self.seen: list[str] = []
        self.on_exception: Callable[[], None] | None = None  # e.g. wake a harness waiting on the thread
        self._previous = None

    def __enter__(self) -> "_ThreadExceptions":
        self._previous = threading.excepthook
        threading.excepthook = self._hook
        return self

    def _hook(self, args) -> None:
        name = args.thread.name if args.thread is not None else "?"
        text = "".join(traceback.format_exception(args.exc_type, args.exc_value, args.exc_traceback))
        self.seen.append(f"thread {name}: {text.strip().splitlines()[-1]}\n{text}")
        if self.on_exception is not None:
            self.on_exception()

    def __exit__(self, *exc) -> None:
        threading.excepthook = self._previous


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _mirror() -> M.MAVLink:
    """A parser set up as pymavlink's connections set theirs up (robust parsing), fed the same
    bytes as the target: it says what the target decoded, without looking inside it."""
    mav = M.MAVLink(None)
    mav.robust_parsing = True
    return mav


def _what(pkt: FuzzPacket, decoded: list) -> str:
    """The packet in words: what was drawn, how it was mutated, and what a parser made of it."""
    names = [m.get_type() for m in decoded if m.get_type() != "BAD_DATA"]
    return f"{pkt.message} {pkt.mutation}, decoded as {'+'.join(names) or 'nothing'}"


def _brief(m) -> str:
    """A decoded command in words: its type, command number and parameters."""
    if m.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
        names = ("param1", "param2", "param3", "param4") + (("param5", "param6", "param7")
                                                             if m.get_type() == "COMMAND_LONG" else ("x", "y", "z"))
        return f"{m.get_type()} command {m.command} to {m.target_system}/{m.target_component} " \
               f"params {[getattr(m, n) for n in names]}"
    return str(m)[:200]


def udp_drops(port: int) -> int | None:
    """Datagrams the kernel dropped on the UDP socket bound to `port` (Linux /proc/net/udp;
    None elsewhere): a fuzzer that outruns its target fuzzes nothing, so this is reported."""
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        cols = line.split()
        if len(cols) > 12 and int(cols[1].split(":")[1], 16) == port:
            return int(cols[-1])
    return None


def _parse_all(mav: M.MAVLink, data: bytes) -> list:
    msgs = mav.parse_buffer(data) or []
    return [m for m in msgs if m is not None]


# -- the link and ground-station targets ----------------------------------------------------------
ANGLE_LIMITS = {"roll": math.pi, "pitch": math.pi, "yaw": 2 * math.pi}  # beyond these an attitude is not one
POSITION_LIMIT_M, VELOCITY_LIMIT_MS, YAW_RATE_LIMIT = 1e6, 1e3, 100.0


def state_problems(state) -> set[str]:
    """What in a VehicleState the geometry must not see: non-finite values, and attitudes,
    positions and velocities no multicopter has (`nonfinite:` and `out_of_range:` prefixes)."""
    problems = set()
    for name in ("position_ned", "velocity_ned"):
        values = np.asarray(getattr(state, name), dtype=float)
        limit = POSITION_LIMIT_M if name == "position_ned" else VELOCITY_LIMIT_MS
        if not np.all(np.isfinite(values)):
            problems.add(f"nonfinite:{name}")
        elif np.any(np.abs(values) > limit):
            problems.add(f"out_of_range:{name}")
    for name in ("roll", "pitch", "yaw", "yaw_rate"):
        value = float(getattr(state, name))
        limit = ANGLE_LIMITS.get(name, YAW_RATE_LIMIT)
        if not math.isfinite(value):
            problems.add(f"nonfinite:{name}")
        elif abs(value) > limit + 1e-5:  # float32 pi is a little above math.pi
            problems.add(f"out_of_range:{name}")
    if state.home_amsl_m is not None and not math.isfinite(state.home_amsl_m):
        problems.add("nonfinite:home_amsl_m")
    return problems


def box_problem(box, width: int, height: int) -> str | None:
    """Why a ground station's requested box may not reach the tracker (None: it may)."""
    if box is None:
        return None
    x, y, w, h = (float(v) for v in box)
    if not all(map(math.isfinite, (x, y, w, h))):
        return f"non-finite box {box}"
    if w <= 0 or h <= 0:
        return f"empty box {box}"
    if x < 0 or y < 0 or x + w > width + 1e-6 or y + h > height + 1e-6:
        return f"box {tuple(round(v, 2) for v in box)} not inside the {width}x{height} image"
    return None


class LinkFuzzer:
    """A real PymavlinkLink on a loopback port, fed packet by packet from the fuzzer's socket.

    After each packet the harness waits until the link's receiver thread has read it and gone
    idle (a pymavlink idle hook reports the bytes read), then checks the thread, the swallowed
    handler exceptions, the VehicleState snapshot, and (gcs) the requested box and the ACK that
    every decoded command for component 191 must get. `plant_fault_at` makes the receiver
    thread raise right after reading that packet: the harness's own test that it catches and
    names an escaping exception."""

    def __init__(self, target: str = "link", plant_fault_at: int | None = None, packet_timeout_s: float = 2.0) -> None:
        if target not in ("link", "gcs"):
            raise ValueError("LinkFuzzer fuzzes the link or gcs target")
        self.target, self.plant_fault_at, self.packet_timeout_s = target, plant_fault_at, packet_timeout_s

    # the receiver thread's idle hook: how many bytes the link had read when it last went idle
    def _idle(self, conn) -> None:
        if self._plant_bytes is not None and conn.mav.total_bytes_received >= self._plant_bytes:
            self._plant_bytes = None  # raised before the harness hears that the packet was read
            raise RuntimeError("planted fault in the receiver thread")
        with self._cond:
            self._idle_bytes = conn.mav.total_bytes_received
            self._idle_calls += 1
            self._cond.notify_all()

    def _wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def run(self, packets: int, seed: int = 0, start: int = 0) -> FuzzReport:
        from companion.gcs import GroundStationInterface
        from companion.vehicle.pymavlink_link import PymavlinkLink

        report = FuzzReport(self.target, seed, start, packets)
        collector = _Collector()
        companion_log = logging.getLogger("companion")
        companion_log.addHandler(collector)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        link = None
        self._exc_reported = 0
        with _ThreadExceptions() as excepts:
            try:
                port = _free_udp_port()
                link = PymavlinkLink(f"udpin:127.0.0.1:{port}", "px4")
                gcs = GroundStationInterface(link, *IMAGE_SIZE) if self.target == "gcs" else None
                self._cond = threading.Condition()
                self._idle_bytes, self._idle_calls, self._plant_bytes = 0, 0, None
                self._exc_reported = 0
                link.conn.idle_hooks.append(self._idle)
                excepts.on_exception = self._wake
                addr = ("127.0.0.1", port)
                self._fuzz(report, link, gcs, sock, addr, collector, excepts, seed, start, packets)
                self._afterwards(report, link, gcs, sock, addr, excepts)
            finally:
                if link is not None:
                    link.close()
                sock.close()
                companion_log.removeHandler(collector)
                for text in excepts.seen[self._exc_reported:]:  # any thread, any time: before, after
                    report.fail(Failure("thread_exception", seed, None, text.splitlines()[0]))
        return report

    def _sent(self, sock: socket.socket, addr, data: bytes) -> None:
        while True:
            try:
                sock.sendto(data, addr)
                return
            except BlockingIOError:
                time.sleep(0.001)

    def _wait_idle(self, link, excepts: _ThreadExceptions, seen_exceptions: int) -> bool:
        """Until the receiver has read everything sent and gone idle; False if it did not (an
        exception, a dead thread: `PymavlinkLink._thread` is only looked at, never touched)."""
        with self._cond:
            return self._cond.wait_for(lambda: (self._idle_bytes >= self._base + self._bytes and self._idle_calls >
                                                self._calls_before) or len(excepts.seen) > seen_exceptions
                                       or not link._thread.is_alive(), self.packet_timeout_s) \
                and len(excepts.seen) == seen_exceptions and link._thread.is_alive()

    def _replies(self, sock: socket.socket, parser: M.MAVLink) -> list:
        out = []
        while True:
            try:
                data = sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return out
            out += _parse_all(parser, data)

    def _fuzz(self, report: FuzzReport, link, gcs, sock, addr, collector: _Collector, excepts: _ThreadExceptions,
              seed: int, start: int, packets: int) -> None:
        mirror, replies = _mirror(), _mirror()
        # one valid heartbeat first: the link learns the fuzzer's address and the first-byte logic runs
        hello = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 3, 3).pack(
            M.MAVLink(None, 1, 1))
        self._base, self._bytes = 0, 0
        self._calls_before = self._idle_calls
        self._sent(sock, addr, hello)
        _parse_all(mirror, hello)
        self._bytes = len(hello)
        if not self._wait_idle(link, excepts, 0):
            report.fail(Failure("receiver_stalled", seed, None, "the link never read the first heartbeat"))
            return
        bad_before: set[str] = set()
        pending_since = start
        warnings_seen = len(collector.records)
        t0 = time.perf_counter()
        decoded: Counter = Counter()
        mutations: Counter = Counter()
        for index in range(start, start + packets):
            pkt = fuzz_packet(seed, index, self.target)
            mutations[pkt.mutation] += 1
            if mirror.buf_len() == 0:
                pending_since = index  # no earlier bytes wait in the parser: this packet stands alone
            expected = _parse_all(mirror, pkt.data)
            what = _what(pkt, expected)
            if pending_since < index:  # e.g. a frame flagged signed takes the next packet's first 13 bytes
                what += f"; the parser held bytes from packet {pending_since} on (replay {pending_since}..{index})"
            for m in expected:
                decoded["UNKNOWN" if m.get_type().startswith("UNKNOWN") else m.get_type()] += 1
            if self.plant_fault_at == index:
                self._plant_bytes = self._base + self._bytes + len(pkt.data)
            seen_exc = len(excepts.seen)
            self._calls_before = self._idle_calls
            self._sent(sock, addr, pkt.data)
            self._bytes += len(pkt.data)
            report.bytes_sent += len(pkt.data)
            idle = self._wait_idle(link, excepts, seen_exc)
            if len(excepts.seen) > seen_exc:
                self._exc_reported = len(excepts.seen)
                for text in excepts.seen[seen_exc:]:
                    report.fail(Failure("thread_exception", seed, index, text.splitlines()[0] + " | " +
                                        " / ".join(text.splitlines()[-3:]), pkt.data.hex()))
            if len(excepts.seen) > seen_exc:
                link._thread.join(0.5)  # the hook runs in the dying thread: let it end
            if not link._thread.is_alive():
                report.fail(Failure("receiver_died", seed, index, "the link's receiver thread is dead", pkt.data.hex()))
                break
            if not idle:
                report.fail(Failure("receiver_stalled", seed, index,
                                    f"the receiver did not go idle within {self.packet_timeout_s:.1f} s",
                                    pkt.data.hex()))
                continue
            for record in collector.records[warnings_seen:]:
                commands = ",".join(str(m.command) for m in expected if m.get_type() in ("COMMAND_LONG", "COMMAND_INT"))
                report.fail(Failure("handler_exception", seed, index,
                                    f"{record.name}: {record.getMessage()} ({what})",
                                    pkt.data.hex(), group=f"{record.getMessage()} (command {commands or '-'})"))
            warnings_seen = len(collector.records)
            bad = state_problems(link.snapshot())
            for problem in sorted(bad - bad_before):
                kind, name = problem.split(":")
                report.fail(Failure(f"state_{kind}", seed, index, f"VehicleState.{name} became {kind.replace('_', ' ')}"
                                    f" after {what}", pkt.data.hex(), group=name))
            bad_before = bad
            if gcs is not None:
                box = gcs.take_requested_box()  # each packet's box judged alone
                problem = box_problem(box, *IMAGE_SIZE)
                commands = [m for m in expected if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")
                            and m.target_component == COMPANION_COMPONENT]
                if problem:
                    report.fail(Failure("gcs_box", seed, index, f"{problem} after {what}", pkt.data.hex(),
                                        group=("non-finite" if problem.startswith("non-finite") else "empty"
                                               if problem.startswith("empty") else "outside the image")
                                        + f", command {','.join(str(m.command) for m in commands)}"))
                acks = [m for m in self._replies(sock, replies) if m.get_type() == "COMMAND_ACK"]
                for cmd in commands:
                    if not any(a.command == cmd.command for a in acks):
                        report.fail(Failure("gcs_no_ack", seed, index, f"no COMMAND_ACK to {_brief(cmd)}",
                                            pkt.data.hex(), group=f"command {cmd.command}"))
            elif index % 64 == 0:
                self._replies(sock, replies)  # heartbeats: keep the socket drained
        report.seconds = time.perf_counter() - t0
        report.decoded = dict(decoded)
        report.mutations = dict(mutations)
        drops = udp_drops(addr[1])
        if drops is not None:
            report.notes.append(f"datagrams the kernel dropped before the link read them: {drops}")

    def _afterwards(self, report: FuzzReport, link, gcs, sock, addr, excepts: _ThreadExceptions) -> None:
        """The pass criteria after the fuzz: the receiver alive and tracking a valid heartbeat
        and attitude (and, with the ground-station interface, answering a valid command)."""
        seed = report.seed
        if not link._thread.is_alive():
            report.fail(Failure("receiver_died", seed, None, "the receiver thread is dead after the fuzz"))
            return
        enc = M.MAVLink(None, 1, 1)
        before = link.snapshot().last_heartbeat
        probe = (bytes(300) +  # completes any frame a fuzzed header left open; the parser then resynchronises
                 M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0x81, 6 << 16, 4, 3).pack(enc)
                 + M.MAVLink_attitude_message(1000, 0.125, -0.0625, 1.5, 0, 0, 0.25).pack(enc)
                 + M.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.5, 0.0, 0.0).pack(enc))
        ok, st = False, None
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not ok:
            self._sent(sock, addr, probe)
            time.sleep(0.05)
            st = link.snapshot()
            ok = (st.last_heartbeat is not None and st.last_heartbeat != before and st.mode == "OFFBOARD"
                  and st.armed and abs(st.roll - 0.125) < 1e-6 and abs(st.yaw - 1.5) < 1e-6
                  and np.allclose(st.position_ned, [1, 2, -3]))
        if not ok:
            report.fail(Failure("not_tracking", seed, None, f"a valid heartbeat/attitude/position after the fuzz was "
                                f"not tracked: mode {getattr(st, 'mode', None)}, roll {getattr(st, 'roll', None)}"))
        if gcs is not None:
            replies = _mirror()
            self._replies(sock, replies)
            gcs_enc = M.MAVLink(None, 255, 190)
            track = M.MAVLink_command_long_message(1, COMPANION_COMPONENT, M.MAV_CMD_CAMERA_TRACK_RECTANGLE, 0,
                                                   0.25, 0.25, 0.75, 0.75, 0, 0, 0).pack(gcs_enc)
            acked, box = False, None
            end = time.monotonic() + 3.0
            while time.monotonic() < end and not acked:
                self._sent(sock, addr, bytes(300) + track)
                time.sleep(0.05)
                acked = any(m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_CAMERA_TRACK_RECTANGLE
                            and m.result == M.MAV_RESULT_ACCEPTED for m in self._replies(sock, replies))
                box = gcs.take_requested_box() or box
            if not acked or box != (160.0, 120.0, 320.0, 240.0):
                report.fail(Failure("gcs_not_answering", seed, None, f"a valid CAMERA_TRACK_RECTANGLE after the fuzz: "
                                    f"ACK {acked}, box {box}"))


# -- the simulator target --------------------------------------------------------------------------------
class SimFuzzer:
    """`statrack sim` (PX4 personality) as its own process on a loopback UDP port, fed in
    batches; each batch ends with 300 zero bytes (closing any frame a fuzzed header opened) and
    a TIMESYNC whose answer proves the simulator read the batch and is still running.

    Checked: the process alive after every batch and answering; the "ignored ..." warnings and
    tracebacks in its log (an exception inside its handlers, survived); after the fuzz, a
    COMMAND_LONG still ACKed, its telemetry finite and a clean exit on SIGTERM.
    `plant_fault_at` kills the process at that packet: the harness's own test that a dead
    simulator is caught and its batch named."""

    def __init__(self, batch: int = 100, plant_fault_at: int | None = None, speed: float = 1.0,
                 log_path: Path | None = None) -> None:
        self.batch, self.plant_fault_at, self.speed, self.log_path = batch, plant_fault_at, speed, log_path

    def run(self, packets: int, seed: int = 0, start: int = 0) -> FuzzReport:
        from companion.commands.sim import start_simulator, stop_simulator

        report = FuzzReport("sim", seed, start, packets)
        tmp = None
        log_path = self.log_path
        if log_path is None:
            tmp = tempfile.TemporaryDirectory(prefix="statrack-fuzz-")
            log_path = Path(tmp.name) / "sim.log"
        port = _free_udp_port()
        proc = start_simulator("px4", [f"udpin:127.0.0.1:{port}"], ["--speed", f"{self.speed:g}"], log_path=log_path)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        self._addr, self._sock, self._parser = ("127.0.0.1", port), sock, _mirror()
        self._messages: dict[str, object] = {}
        self._log_offset = 0
        killed = False
        try:
            if not self._sync(SYNC_TOKEN - 1, timeout_s=20.0):
                report.fail(Failure("sim_unresponsive", seed, None, "no TIMESYNC answer before the fuzz"))
                return report
            self._log_offset = log_path.stat().st_size
            killed = self._fuzz(report, proc, log_path, seed, start, packets)
            if not killed and proc.poll() is None:
                self._afterwards(report, proc)
        finally:
            sock.close()
            code = stop_simulator(proc) if proc.poll() is None else proc.returncode
            if not killed and self.plant_fault_at is None and code != 0:
                report.fail(Failure("sim_exit", seed, None, f"the simulator exited with status {code} on SIGTERM"))
            text = log_path.read_text(errors="replace") if log_path.exists() else ""
            if "Traceback" in text:
                at = text.index("Traceback")
                report.fail(Failure("sim_traceback", seed, None, text[at:at + 2000]))
            if tmp is not None:
                tmp.cleanup()
        return report

    def _send(self, data: bytes) -> None:
        while True:
            try:
                self._sock.sendto(data, self._addr)
                return
            except BlockingIOError:
                time.sleep(0.001)

    def _drain(self) -> list:
        out = []
        while True:
            try:
                data = self._sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return out
            for m in _parse_all(self._parser, data):
                if m.get_srcSystem() == 1:
                    self._messages[m.get_type()] = m
                out.append(m)

    def _sync(self, token: int, timeout_s: float = 3.0) -> bool:
        """Send the end-of-batch probe until the simulator answers it (True) or `timeout_s`."""
        enc = M.MAVLink(None, 255, 190)
        probe = bytes(300) + M.MAVLink_timesync_message(0, token).pack(enc)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self._send(probe)
            resend = time.monotonic() + 0.3
            while time.monotonic() < resend:
                if any(m.get_type() == "TIMESYNC" and m.ts1 == token for m in self._drain()):
                    return True
                time.sleep(0.002)
        return False

    def _fuzz(self, report: FuzzReport, proc, log_path: Path, seed: int, start: int, packets: int) -> bool:
        mirror = _mirror()
        decoded: Counter = Counter()
        mutations: Counter = Counter()
        t0 = time.perf_counter()
        for lo in range(start, start + packets, self.batch):
            hi = min(lo + self.batch, start + packets)
            batch = [fuzz_packet(seed, i, "sim") for i in range(lo, hi)]
            parsed = []
            for pkt in batch:
                if self.plant_fault_at == pkt.index:
                    proc.kill()
                    proc.wait()
                self._send(pkt.data)
                report.bytes_sent += len(pkt.data)
                mutations[pkt.mutation] += 1
                msgs = _parse_all(mirror, pkt.data)
                parsed.append((pkt, msgs))
                for m in msgs:
                    decoded["UNKNOWN" if m.get_type().startswith("UNKNOWN") else m.get_type()] += 1
            _parse_all(mirror, bytes(300))  # the probe's zeros, as the simulator sees them
            answered = self._sync(SYNC_TOKEN + hi) if proc.poll() is None else False
            if proc.poll() is not None:
                report.fail(Failure("sim_died", seed, lo, f"the simulator exited with status {proc.returncode}",
                                    index_end=hi))
                report.seconds = time.perf_counter() - t0
                return True
            if not answered:
                report.fail(Failure("sim_unresponsive", seed, lo, "no TIMESYNC answer within 3 s", index_end=hi))
            self._check_log(report, log_path, seed, lo, hi, parsed)
        report.seconds = time.perf_counter() - t0
        report.decoded, report.mutations = dict(decoded), dict(mutations)
        drops = udp_drops(self._addr[1])
        if drops is not None:
            report.notes.append(f"datagrams the kernel dropped before the simulator read them: {drops}")
        return False

    def _new_warnings(self, log_path: Path) -> list[str]:
        with open(log_path, "rb") as f:
            f.seek(self._log_offset)
            new = f.read()
        self._log_offset += len(new)
        return [line.strip() for line in new.decode(errors="replace").splitlines()
                if " WARNING " in line or "Traceback" in line]

    def _check_log(self, report: FuzzReport, log_path: Path, seed: int, lo: int, hi: int, parsed) -> None:
        """The simulator's warnings since the last batch. Each 'ignored TYPE ...' names the
        packets of that type in the batch; where there are several, each is sent again on its
        own (with a round trip after it) until the warning comes back, which names the packet."""
        for line in self._new_warnings(log_path):
            kind = line.split("ignored ", 1)[1].split(" ", 1)[0] if "ignored " in line else None
            candidates = [pkt for pkt, msgs in parsed if kind and any(m.get_type() == kind for m in msgs)]
            found = candidates[0] if len(candidates) == 1 else None
            reason = line.split(": ", 2)[-1] if kind else None
            for pkt in candidates if len(candidates) > 1 else ():
                self._send(bytes(300) + pkt.data)
                self._sync(SYNC_TOKEN + 2 ** 40 + pkt.index)
                again = self._new_warnings(log_path)
                if any(f"ignored {kind} " in a and a.endswith(reason) for a in again):
                    found = pkt
                    break
            if found is not None:
                msgs = [m for m in _parse_all(_mirror(), found.data) if m.get_type() == kind]
                commands = ",".join(str(getattr(m, "command", "-")) for m in msgs)
                report.fail(Failure("sim_handler_exception", seed, found.index,
                                    f"{line.split(' WARNING ', 1)[-1]} ({'; '.join(_brief(m) for m in msgs)})",
                                    found.data.hex(), group=f"{kind} {commands}: {reason}"))
            else:
                report.fail(Failure("sim_handler_exception", seed, lo, line.split(" WARNING ", 1)[-1] +
                                    f" (candidates {[p.index for p in candidates]})", index_end=hi,
                                    group=f"{kind}: {reason}"))

    def _afterwards(self, report: FuzzReport, proc) -> None:
        seed = report.seed
        enc = M.MAVLink(None, 255, 190)
        cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                             0, 0, 0, 0, 0, 0).pack(enc)
        acked = False
        end = time.monotonic() + 5.0
        while time.monotonic() < end and not acked:
            self._send(bytes(300) + cmd)
            t = time.monotonic() + 0.3
            while time.monotonic() < t and not acked:
                acked = any(m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE
                            for m in self._drain())
                time.sleep(0.005)
        if not acked:
            report.fail(Failure("sim_not_answering", seed, None,
                                "no COMMAND_ACK to a valid COMMAND_LONG after the fuzz"))
        self._messages.pop("HEARTBEAT", None)
        end = time.monotonic() + 3.0
        while time.monotonic() < end and "HEARTBEAT" not in self._messages:
            self._drain()
            time.sleep(0.02)
        if "HEARTBEAT" not in self._messages:
            report.fail(Failure("sim_not_answering", seed, None, "no HEARTBEAT within 3 s after the fuzz"))
        for kind, names in (("LOCAL_POSITION_NED", ("x", "y", "z", "vx", "vy", "vz")),
                            ("ATTITUDE", ("roll", "pitch", "yaw"))):
            m = self._messages.get(kind)
            if m is not None and not all(math.isfinite(getattr(m, n)) for n in names):
                report.fail(Failure("sim_nonfinite_telemetry", seed, None, f"{m} after the fuzz"))
        if proc.poll() is not None:
            report.fail(Failure("sim_died", seed, None, f"the simulator exited with status {proc.returncode}"))


# The findings of the 2026-12-18 full run (docs/experiments/2026-12-18-mavlink-fuzzing.md), by
# target: a caller may report them apart from new failures (`FuzzReport.new_failures`).
KNOWN_FINDINGS: dict[str, frozenset[str]] = {  # none open: each one found was fixed (docs/experiments)
    "link": frozenset(),
    "gcs": frozenset(),
    "sim": frozenset(),
}


# -- entry points --------------------------------------------------------------------------------------
def fuzz_target(target: str, packets: int, seed: int = 0, start: int = 0,
                plant_fault_at: int | None = None) -> FuzzReport:
    """Fuzz one target ("link", "gcs" or "sim") with packets start..start+packets-1 of `seed`."""
    if target in ("link", "gcs"):
        return LinkFuzzer(target, plant_fault_at=plant_fault_at).run(packets, seed, start)
    if target == "sim":
        return SimFuzzer(plant_fault_at=plant_fault_at).run(packets, seed, start)
    raise ValueError(f"target must be one of {TARGETS}, got {target!r}")


def run_fuzz(packets: int, seed: int = 0, targets: Sequence[str] = TARGETS,
             progress: Callable[[FuzzReport], None] | None = None) -> list[FuzzReport]:
    """Every target in turn, `packets` each: what `statrack faults --fuzz N` runs; passed
    when every report passed."""
    reports = []
    for target in targets:
        report = fuzz_target(target, packets, seed)
        if progress is not None:
            progress(report)
        reports.append(report)
    return reports
