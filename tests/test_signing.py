"""MAVLink 2 signing (`--signing-key`, `companion.mavlink_signing`): key files, the embedded simulator's
signed links, the companion's ground-station path on its pymavlink link, a signed lockstep
flight, and the command line's refusals.

Real processes and real MAVLink over UDP on loopback. A packet that must be ignored is judged
once a signed "marker" command sent after it has been answered: loopback UDP keeps the order and
both receivers handle their packets in order, so by then the packet under test has been handled
or dropped, and any answer to it would have come before the marker's."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from companion.commands.sim import free_port  # noqa: E402
from companion.gcs import GroundStationInterface  # noqa: E402
from companion.vehicle.pymavlink_link import PymavlinkLink  # noqa: E402
from companion.mavlink_signing import (SigningConfig, SigningKeyError, enable_signing, key_from_text, load_key,  # noqa: E402
                             packet_timestamp, passphrase_key, signing_timestamp)
from companion.mavlink_signing.guard import TICKS_PER_S  # noqa: E402
from tests.sim_helpers import Client, simulator  # noqa: E402

M = mavutil.mavlink
KEY = hashlib.sha256(b"statrack signing test key").digest()
OTHER_KEY = hashlib.sha256(b"somebody else's key").digest()
ARM, REQUEST_MESSAGE = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_REQUEST_MESSAGE
TRACK_RECTANGLE, STOP_TRACKING = M.MAV_CMD_CAMERA_TRACK_RECTANGLE, M.MAV_CMD_CAMERA_STOP_TRACKING
AUTOPILOT, COMPANION = (1, 1), (1, 191)


def write_key(tmp_path: Path, text: str, name: str = "key") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


class Peer(Client):
    """A ground station on a socket of its own, signing with `key` (None: unsigned), keeping
    every message it receives so that a test can look at what came after a moment."""

    def __init__(self, url: str, key: bytes | None = None, sysid: int = 255) -> None:
        super().__init__(url, sysid=sysid)
        self.guard = enable_signing(self.conn, SigningConfig(key), f"test peer {sysid}") if key else None
        self.received: list = []

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            while (msg := self.conn.recv_msg()) is not None:
                if msg.get_type() == "BAD_DATA":
                    continue
                self.received.append(msg)
                if msg.get_type() == "HEARTBEAT" and msg.autopilot != M.MAV_AUTOPILOT_INVALID:
                    self.autopilot_heartbeat = msg
            if time.monotonic() >= end:
                return
            time.sleep(0.01)

    def send_command(self, target: tuple[int, int], command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(*target, command, 0, *p)

    def acks(self, command: int, since: int) -> list:
        self.pump()
        return [m for m in self.received[since:] if m.get_type() == "COMMAND_ACK" and m.command == command]

    def wait_ack(self, command: int, since: int, timeout: float = 10.0):
        return self.wait_until(lambda: (self.acks(command, since) or [None])[0], timeout, what=f"ACK of {command}")

    def hello(self, component: int, timeout: float = 20.0):
        """Heartbeats until the other side's heartbeat (from `component`) arrives: a UDP server
        sends to a client only once it has heard from it."""
        def heard():
            return next((m for m in self.received if m.get_type() == "HEARTBEAT"
                         and m.get_srcComponent() == component), None)

        def beat():
            self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

        return self.wait_until(heard, timeout, step=beat, what=f"a heartbeat from component {component}")

    def marker(self, target: tuple[int, int], message_id: int) -> None:
        """A signed REQUEST_MESSAGE, and its answer: everything sent before it has been handled."""
        mark = len(self.received)
        self.send_command(target, REQUEST_MESSAGE, message_id)
        assert self.wait_ack(REQUEST_MESSAGE, mark).result == M.MAV_RESULT_ACCEPTED


def armed(heartbeat) -> bool:
    return bool(heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def fresh_heartbeat(gcs: Peer):
    gcs.autopilot_heartbeat = None
    return gcs.wait_until(lambda: gcs.autopilot_heartbeat, 5.0, what="a fresh autopilot heartbeat")


def signed_packet(key: bytes, msg, timestamp: int, link_id: int, sysid: int = 255, compid: int = 190) -> bytes:
    """`msg` packed and signed by pymavlink's own signing with a timestamp of our choosing."""
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key, mav.signing.sign_outgoing = key, True
    mav.signing.link_id, mav.signing.timestamp = link_id, timestamp
    return bytes(msg.pack(mav))


def arm_message(arm: bool = True):
    return M.MAVLink_command_long_message(*AUTOPILOT, ARM, 0, 1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0)


@contextlib.contextmanager
def signed_simulator(tmp_path: Path):
    """A PX4 simulator with signing on a UDP server link: (the clients' URL, its address, its log)."""
    port = free_port()
    log = tmp_path / "sim.log"
    with simulator("px4", f"udpin:127.0.0.1:{port}", log, "--boot-time", "0.5", "--signing-key",
                   str(write_key(tmp_path, KEY.hex() + "\n"))):
        yield f"udpout:127.0.0.1:{port}", ("127.0.0.1", port), log


def ready_gcs(url: str) -> Peer:
    gcs = Peer(url, KEY)
    gcs.hello(component=1)
    gcs.wait_until(lambda: (hb := gcs.latest("HEARTBEAT")) is not None and hb.system_status == M.MAV_STATE_STANDBY,
                   20.0, what="the simulator ready to arm")
    return gcs


def assert_not_armed_by(gcs: Peer, mark: int) -> None:
    """Nothing sent since `mark` armed the vehicle: no ACK of an arming, and a fresh heartbeat
    says disarmed (the marker makes sure the packets under test have been handled)."""
    gcs.marker(AUTOPILOT, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert gcs.acks(ARM, mark) == []
    assert not armed(fresh_heartbeat(gcs))


def wait_for_text(path: Path, text: str, timeout: float = 5.0) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in (content := path.read_text()):
            return content
        time.sleep(0.05)
    raise AssertionError(f"{text!r} not in {path}:\n{path.read_text()[-2000:]}")


# -- key files ---------------------------------------------------------------------------------
def test_a_key_file_holds_64_hex_digits_or_a_passphrase(tmp_path):
    assert load_key(write_key(tmp_path, KEY.hex().upper() + "\n")) == KEY  # the key itself, either case
    # a passphrase: its SHA-256, as MAVProxy's `signing setup` makes the key (sha256 of the ASCII bytes)
    passphrase = write_key(tmp_path, "  correct-horse-battery\n\n")
    assert load_key(passphrase) == hashlib.sha256(b"correct-horse-battery").digest()
    assert passphrase_key("x") == hashlib.sha256(b"x").digest()
    # hex digits of another length, or with 0x, are a passphrase too (and said so in the log)
    assert key_from_text(KEY.hex()[:-1]) == hashlib.sha256(KEY.hex()[:-1].encode()).digest()
    assert key_from_text("0x" + KEY.hex()) == hashlib.sha256(("0x" + KEY.hex()).encode()).digest()
    with pytest.raises(ValueError):
        SigningConfig(KEY[:16])
    assert KEY.hex() not in repr(SigningConfig(KEY))


@pytest.mark.parametrize("case, says", [("missing", "no such file"), ("empty", "is empty"), ("blank", "is empty"),
                                        ("folder", "is a folder"), ("unreadable", "cannot be read"),
                                        ("binary", "is not text"), ("two lines", "holds 2 lines")])
def test_a_bad_key_file_is_refused_in_one_line(tmp_path, case, says):
    path = tmp_path / "key"
    if case == "empty":
        path.write_text("")
    elif case == "blank":
        path.write_text(" \n\t\n")
    elif case == "folder":
        path.mkdir()
    elif case == "unreadable":  # a path through a file: unreadable even for root
        path.write_text(KEY.hex())
        path = path / "key"
    elif case == "binary":
        path.write_bytes(b"\xff\xfe\x00key")
    elif case == "two lines":
        path.write_text("one\ntwo\n")
    with pytest.raises(SigningKeyError, match=says) as info:
        load_key(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


# -- the simulator ------------------------------------------------------------------------------
def test_a_signed_peer_commands_the_signed_simulator(tmp_path):
    with signed_simulator(tmp_path) as (url, _, log):
        gcs = ready_gcs(url)
        assert gcs.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
        heartbeat = gcs.wait_until(lambda: (hb := gcs.latest("HEARTBEAT")) is not None and armed(hb) and hb, 5.0,
                                   what="armed")
        assert heartbeat.get_signed() and gcs.conn.mav.signing.goodsig_count > 0  # the simulator signs, too
        assert sum(gcs.guard.rejected.values()) == 0
    assert "rejected" not in log.read_text()


@pytest.mark.parametrize("key, reason", [(None, "unsigned"), (OTHER_KEY, "bad signature")],
                         ids=["unsigned", "another key"])
def test_an_unsigned_or_wrongly_signed_command_is_ignored_by_the_simulator(tmp_path, key, reason):
    with signed_simulator(tmp_path) as (url, _, log):
        gcs = ready_gcs(url)
        mark = len(gcs.received)
        intruder = Peer(url, key)  # the ground station's own system and component ids: only the signature differs
        intruder.send_command(AUTOPILOT, ARM, 1)
        assert_not_armed_by(gcs, mark)
        wait_for_text(log, f"rejected a packet ({reason}, COMMAND_LONG)")
        intruder.close()


def test_replayed_and_old_signed_packets_are_ignored_by_the_simulator(tmp_path):
    with signed_simulator(tmp_path) as (url, address, log):
        gcs = ready_gcs(url)
        wire: list[bytes] = []  # what the ground station's pymavlink put on the wire, as a listener captures it
        gcs.conn.mav.set_send_callback(lambda m: wire.append(bytes(m.get_msgbuf())))
        assert gcs.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
        captured = next(b for b in wire if b[7:10] == bytes([M.MAVLINK_MSG_ID_COMMAND_LONG, 0, 0]))
        gcs.wait_until(lambda: (hb := gcs.latest("HEARTBEAT")) is not None and armed(hb), 5.0, what="armed")
        assert gcs.command(ARM, 0) == M.MAV_RESULT_ACCEPTED
        gcs.wait_until(lambda: (hb := gcs.latest("HEARTBEAT")) is not None and not armed(hb), 5.0, what="disarmed")
        link_id, stamp = packet_timestamp(captured)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
            # 1. the captured arming, resent as it was: its stream has newer timestamps since
            mark = len(gcs.received)
            attacker.sendto(captured, address)
            assert_not_armed_by(gcs, mark)
            # 2. signed with the key on the ground station's stream, 10 s old: older than the stream's newest
            mark = len(gcs.received)
            attacker.sendto(signed_packet(KEY, arm_message(), signing_timestamp() - 10 * TICKS_PER_S, link_id), address)
            assert_not_armed_by(gcs, mark)
            # 3. a stream the simulator has not seen (another link id), two minutes behind its clock
            mark = len(gcs.received)
            attacker.sendto(signed_packet(KEY, arm_message(), signing_timestamp() - 120 * TICKS_PER_S, 77), address)
            assert_not_armed_by(gcs, mark)
            # the spec's window for a new stream is one minute: 10 s behind is accepted (a harmless request)
            mark = len(gcs.received)
            request = M.MAVLink_command_long_message(*AUTOPILOT, REQUEST_MESSAGE, 0,
                                                     M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            attacker.sendto(signed_packet(KEY, request, signing_timestamp() - 10 * TICKS_PER_S, 78), address)
            assert gcs.wait_ack(REQUEST_MESSAGE, mark).result == M.MAV_RESULT_ACCEPTED
        assert stamp < signing_timestamp()
    # the simulator's own count, logged when it stops
    assert "signing rejected 3 packet(s) in all (replayed 2, too old 1)" in log.read_text()


def test_a_forged_packet_does_not_shut_out_the_real_peer(tmp_path):
    """pymavlink stores a stream's timestamp before it checks the signature: a forgery with a
    far-future timestamp on the ground station's stream would make all its packets look
    replayed. With the signature checked first the ground station still commands the vehicle."""
    with signed_simulator(tmp_path) as (url, address, log):
        gcs = ready_gcs(url)
        link_id = gcs.guard.link_id
        future = signing_timestamp() + 3600 * TICKS_PER_S
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
            attacker.sendto(signed_packet(OTHER_KEY, arm_message(False), future, link_id), address)
        assert gcs.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
        wait_for_text(log, "rejected a packet (bad signature, COMMAND_LONG)")


# -- the companion's ground-station path ----------------------------------------------------------
@pytest.fixture
def signed_companion():
    """The companion's pymavlink link with signing, on a UDP server port, carrying the
    camera-tracking protocol as it does in flight: (the URL ground stations use, its address,
    the link, the protocol's interface)."""
    port = free_port()
    link = PymavlinkLink(f"udpin:127.0.0.1:{port}", "px4", signing=SigningConfig(KEY))
    try:
        yield f"udpout:127.0.0.1:{port}", ("127.0.0.1", port), link, GroundStationInterface(link, 640, 480)
    finally:
        link.close()


def test_the_companion_obeys_only_signed_tracking_commands(signed_companion):
    url, address, link, interface = signed_companion
    gcs = Peer(url, KEY)
    gcs.hello(component=COMPANION[1])
    rectangle = (0.1, 0.1, 0.4, 0.5)
    for key in (None, OTHER_KEY):  # unsigned, and signed with another key
        mark = len(gcs.received)
        intruder = Peer(url, key)
        intruder.send_command(COMPANION, TRACK_RECTANGLE, *rectangle)
        intruder.send_command(COMPANION, STOP_TRACKING)
        gcs.marker(COMPANION, M.MAVLINK_MSG_ID_CAMERA_INFORMATION)
        assert gcs.acks(TRACK_RECTANGLE, mark) == [] and gcs.acks(STOP_TRACKING, mark) == []
        assert interface.requested_box is None and not interface.stop_requested
        intruder.close()
    assert link.signing.rejected["unsigned"] == 2 and link.signing.rejected["bad_signature"] == 2

    wire: list[bytes] = []
    gcs.conn.mav.set_send_callback(lambda m: wire.append(bytes(m.get_msgbuf())))
    mark = len(gcs.received)
    gcs.send_command(COMPANION, TRACK_RECTANGLE, *rectangle)
    assert gcs.wait_ack(TRACK_RECTANGLE, mark).result == M.MAV_RESULT_ACCEPTED
    assert interface.take_requested_box() == pytest.approx((64.0, 48.0, 192.0, 192.0))
    mark = len(gcs.received)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:  # the same rectangle, replayed
        attacker.sendto(next(b for b in reversed(wire) if b[7] == M.MAVLINK_MSG_ID_COMMAND_LONG), address)
    gcs.marker(COMPANION, M.MAVLINK_MSG_ID_CAMERA_INFORMATION)
    assert gcs.acks(TRACK_RECTANGLE, mark) == [] and interface.requested_box is None
    assert link.signing.rejected["replayed"] == 1
    mark = len(gcs.received)
    gcs.send_command(COMPANION, STOP_TRACKING)
    assert gcs.wait_ack(STOP_TRACKING, mark).result == M.MAV_RESULT_ACCEPTED and interface.stop_requested
    gcs.close()


# -- the command line ------------------------------------------------------------------------------
def statrack(*argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.cli", *argv], capture_output=True, text=True,
                          timeout=timeout)


def _refused(proc: subprocess.CompletedProcess, command: str, says: str) -> None:
    lines = [line for line in proc.stderr.splitlines() if line.startswith(f"statrack {command}: error: ")]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert len(lines) == 1 and says in lines[0], proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr


@contextlib.contextmanager
def tcp_listeners(count: int):
    """Ports that accept TCP connections, and a function that says whether any was made."""
    servers = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            s.listen(8)
            s.setblocking(False)
            servers.append(s)

        def connected() -> bool:
            for s in servers:
                try:
                    s.accept()[0].close()  # a connection, even one closed since, waits in the queue
                    return True
                except BlockingIOError:
                    pass
            return False

        yield [s.getsockname()[1] for s in servers], connected
    finally:
        for s in servers:
            s.close()


@pytest.mark.parametrize("link, key_text, says", [
    ("mavsdk", KEY.hex(), "--signing-key needs --link pymavlink: MAVSDK cannot sign"),
    ("pymavlink", "", "--signing-key: signing key file"),
], ids=["mavsdk", "empty key file"])
def test_fly_refuses_before_it_connects(tmp_path, link, key_text, says):
    key = write_key(tmp_path, key_text)
    with tcp_listeners(2) as (ports, connected):
        proc = statrack("fly", "--connect", f"tcpout://127.0.0.1:{ports[0]}", "--source",
                        f"sim:tcpout://127.0.0.1:{ports[1]}", "--link", link, "--autopilot", "ardupilot",
                        "--tracker", "truth", "--signing-key", str(key), "--no-record",
                        "--report", str(tmp_path / "r.json"))
        _refused(proc, "fly", says)
        assert not connected(), "nothing may connect before the key is checked"
    _refused(statrack("fly", "--sim", "--link", link, "--signing-key", str(key), "--no-record",
                      "--report", str(tmp_path / "r.json")), "fly", says)


def test_sim_refuses_a_missing_key_file(tmp_path):
    port = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:  # the simulator's client, listening
        listener.bind(("127.0.0.1", port))
        listener.setblocking(False)
        _refused(statrack("sim", "--mavlink", f"udpout:127.0.0.1:{port}", "--signing-key", str(tmp_path / "none")),
                 "sim", "no such file")
        with pytest.raises(BlockingIOError):  # not even a heartbeat went out unsigned
            listener.recv(512)


@pytest.mark.slow
def test_a_signed_lockstep_flight(tmp_path):
    """`statrack fly --sim --signing-key`: the simulator, the companion's link and the camera's
    link all sign, and the mission flies as it does without signing."""
    report = tmp_path / "report.json"
    proc = statrack("fly", "--sim", "--lockstep", "--tracker", "truth", "--seconds", "4", "--sim-boot-time", "1",
                    "--height", "6", "--distance", "8", "--quiet", "--no-record", "--report", str(report),
                    "--signing-key", str(write_key(tmp_path, "a passphrase\n")))
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(report.read_text())
    assert r["end_state"] == "hold" and r["frames"] >= 4 * 20 and r["setpoints_sent"] > 0, r
    assert "rejected" not in proc.stderr, proc.stderr[-3000:]
    assert r["signing"] == {"rejected": {}, "rejected_total": 0, "accepted_unsigned": 0}, r["signing"]
    assert "holds a passphrase" in proc.stderr
