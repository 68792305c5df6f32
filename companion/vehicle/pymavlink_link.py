"""`VehicleLink` over pymavlink: SET_POSITION_TARGET_LOCAL_NED velocity setpoints to PX4
(OFFBOARD) or ArduPilot Copter (GUIDED), with the quirks of each, as the PX4 Offboard and
ArduPilot "Copter Commands in Guided Mode" docs give them and as PX4 SIH and ArduCopter SITL
showed: PX4 wants the setpoint stream before OFFBOARD; ArduPilot streams only HEARTBEAT until
asked with MAV_CMD_SET_MESSAGE_INTERVAL, refuses arming until its GPS/EKF pre-arm checks pass
(saying why in a "PreArm: ..." STATUSTEXT), and forces STABILIZE when its boot ends, so GUIDED is
set before every arming attempt and again before the takeoff.

A receiver thread keeps the newest vehicle state (draining the queue, never acting on stale
messages), collects command ACKs, sends the companion's own HEARTBEAT (onboard controller) at
1 Hz, and answers the camera-tracking protocol through a handler the mission installs. With a
lockstep clock the link is also a lockstep endpoint: it allows each simulated step after what
the companion sent before it (so a setpoint always lands in the step it was sent in), and the
clock waits until the receiver has handled everything up to the simulator's end-of-step marker;
messages are stamped with their own time_boot_ms, or else with the step's end.

With `signing` (MAVLink 2 signing, `companion.mavlink_signing`) every packet sent is signed and a packet
without a valid, newer signature is dropped before it is handled: telemetry, ACKs and the ground
station's camera-tracking commands, which arrive on this link too, alike.

A gimbal's reports (GIMBAL_DEVICE_ATTITUDE_STATUS from any component of the vehicle, and
ArduPilot's MOUNT_STATUS; frames in `companion.gimbal`) go into a history like the vehicle's pose,
read with `gimbal_at(t)`. The link asks for both at 10 Hz with SET_MESSAGE_INTERVAL without
waiting for the answer (a vehicle without a gimbal refuses, and a flight without one must not
take longer), again with the heartbeat until a report arrives, at most GIMBAL_REQUEST_TRIES times.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import queue
import threading
import time
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from ..mavlink_signing import SigningConfig, enable_signing  # noqa: E402

from ..clock import LockstepClock, MonotonicClock  # noqa: E402
from ..gimbal import GimbalAttitude, GimbalHistory, parse_gimbal_message  # noqa: E402
from .base import (LinkError, PoseHistory, VehicleState, arm_when_ready, battery_percent, state_at,  # noqa: E402
                   telemetry_plausible, wait_for_altitude)
from .urls import parse_mavlink_url  # noqa: E402

log = logging.getLogger(__name__)

# one-second tries to open a tcp: link before giving up (pymavlink's default is 3)
TCP_CONNECT_RETRIES = 10
mav = mavutil.mavlink

VELOCITY_YAW_RATE_MASK = 1479  # use vx, vy, vz and yaw_rate; ignore position, acceleration, yaw
PX4_OFFBOARD, PX4_AUTO = 6, 4
PX4_TAKEOFF, PX4_LOITER, PX4_RTL, PX4_LAND = 2, 3, 5, 6  # AUTO sub-modes
AP_GUIDED, AP_LOITER, AP_RTL, AP_LAND, AP_BRAKE = 4, 5, 6, 9, 17
GIMBAL_MESSAGES = ("GIMBAL_DEVICE_ATTITUDE_STATUS", "MOUNT_STATUS")
GIMBAL_HZ = 10.0
GIMBAL_REQUEST_TRIES = 5  # the stream requests sent, 1 s apart, until a gimbal report arrives


class PymavlinkLink:
    name = "pymavlink"

    def __init__(self, url: str, autopilot: str, source_system: int = 1, source_component: int = 191,
                 target_system: int = 1, telemetry_hz: float = 20.0,
                 clock: MonotonicClock | LockstepClock | None = None, signing: SigningConfig | None = None) -> None:
        if autopilot not in ("px4", "ardupilot"):
            raise LinkError(f"autopilot must be px4 or ardupilot, got {autopilot!r}")
        parsed = parse_mavlink_url(url)  # either spelling; a bad URL fails here, before anything opens
        self.url, self.autopilot = parsed.pymavlink, autopilot
        self.target = (target_system, 1)
        self.source_component = source_component
        self.telemetry_hz = telemetry_hz
        try:
            # tcp: an autopilot (SITL, or the simulator fly --sim has just started) may still be
            # coming up: keep trying for TCP_CONNECT_RETRIES seconds, not pymavlink's 3
            self.conn = mavutil.mavlink_connection(self.url, source_system=source_system,
                                                   source_component=source_component, retries=TCP_CONNECT_RETRIES,
                                                   baud=parsed.baud or 57600)
        except Exception as exc:  # pymavlink raises many types for bad URLs / refused sockets
            raise LinkError(f"cannot open MAVLink connection {url!r}: {exc}") from None
        self.signing = enable_signing(self.conn, signing, f"autopilot link {self.url}")  # before anything is sent
        self.state = VehicleState()
        self.history = PoseHistory()
        self.gimbal = GimbalHistory()  # the gimbal's reported attitude by time, when one reports
        self._gimbal_requests_left = 0  # set by request_streams
        self._lock = threading.Lock()
        self._acks: queue.Queue = queue.Queue()
        self._texts: collections.deque = collections.deque(maxlen=32)  # (serial, severity, text)
        self._text_serial = 0
        self._last_refusal: str | None = None  # the reason ArduPilot gave for the last refused arming
        self._stop = threading.Event()
        self.on_message: Callable[[object], None] | None = None  # e.g. camera-tracking commands
        self.rejected_telemetry = 0  # ATTITUDE / LOCAL_POSITION_NED refused as implausible
        self.tap = None  # companion.tlog.MavlinkTap: every message in and out, for .tlog and recording
        self.sent_setpoints = 0
        self.clock = clock or MonotonicClock()
        self._next_heartbeat = -math.inf
        self._step_ms: int | None = None  # lockstep: the step being run, whose time stamps its messages
        self._marker_ms = -1  # lockstep: the simulator's newest end-of-step marker
        self._marker = threading.Condition()
        if self.clock.simulated:
            self.clock.add_endpoint(self)
        self._thread = threading.Thread(target=self._receive, name="mavlink-rx", daemon=True)
        self._thread.start()

    def attach_tap(self, tap) -> None:
        """Log both directions: received messages from the receive thread, sent ones from pymavlink's
        send callback (every thread that sends goes through it)."""
        self.tap = tap
        self.conn.mav.set_send_callback(tap.sent)

    # -- receiving ---------------------------------------------------------------------------
    def _send_heartbeat_if_due(self, now: float) -> None:
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            try:
                self.conn.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                             mav.MAV_STATE_ACTIVE)
            except OSError:
                pass
            if self._gimbal_requests_left > 0:
                self._request_gimbal_streams()

    def _receive(self) -> None:
        while not self._stop.is_set():
            if not self.clock.simulated:  # in lockstep the heartbeat goes with each step's request
                self._send_heartbeat_if_due(self.clock.now())
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError) as exc:
                log.debug("receive error: %s", exc)
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            tap = self.tap
            if tap is not None and msg.get_type() != "BAD_DATA":
                tap.received(msg)
            try:
                self._handle(msg)
            except Exception as exc:  # a malformed message must not kill the link thread
                log.warning("ignored %s: %s", msg.get_type(), exc)

    # -- lockstep (companion.clock.LockstepEndpoint) -----------------------------------------------
    def lockstep_request(self, t_ms: int) -> None:
        self._step_ms = t_ms
        self._send_heartbeat_if_due(self.clock.now())
        self.conn.mav.system_time_send(0, t_ms)

    def lockstep_marker(self, t_ms: int, wait_s: float) -> int:
        """The newest end-of-step marker seen, after waiting up to wait_s for one at t_ms or later
        (everything the link received before that marker has been handled by then)."""
        with self._marker:
            self._marker.wait_for(lambda: self._marker_ms >= t_ms, wait_s)
            return self._marker_ms

    def _stamp(self, msg) -> float:
        """When a message was sent: in lockstep the simulator's boot time is the companion's clock,
        so a message that carries time_boot_ms is stamped with it, any other with its step's end."""
        if self.clock.simulated and self._step_ms is not None:
            boot_ms = getattr(msg, "time_boot_ms", None)
            return boot_ms / 1000.0 if boot_ms is not None else self._step_ms / 1000.0
        return self.clock.now()

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT") and self.on_message is not None \
                and msg.target_component == self.source_component:
            self.on_message(msg)  # e.g. a ground station's camera-tracking command, routed by the autopilot
            return
        if msg.get_srcSystem() != self.target[0]:
            return
        if self.clock.simulated:
            if kind == "SYSTEM_TIME" and msg.get_srcComponent() == self.target[1]:
                with self._marker:  # the end of a lockstep step: everything before it has been handled
                    self._marker_ms = max(self._marker_ms, int(msg.time_boot_ms))
                    self._marker.notify_all()
                return
            if self._marker_ms < 0:
                return  # the simulator's discovery heartbeats come at wall-clock moments: not the flight's
        if kind == "COMMAND_ACK" and getattr(msg, "target_component", self.source_component) in (0, self.source_component):
            self._acks.put(msg)
        if kind in GIMBAL_MESSAGES:  # from the autopilot or a gimbal device component of the vehicle
            self._gimbal_report(msg)
            return
        if msg.get_srcComponent() != self.target[1]:
            return
        if kind == "STATUSTEXT":
            self._status_text(msg)
            return
        now = self._stamp(msg)
        with self._lock:
            st = self.state
            if kind == "HEARTBEAT" and msg.autopilot != mav.MAV_AUTOPILOT_INVALID:
                st.last_heartbeat = now
                st.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                st.custom_mode = int(msg.custom_mode)
                st.mode = self._mode_name(int(msg.custom_mode))
            elif kind in ("LOCAL_POSITION_NED", "ATTITUDE") and not telemetry_plausible(msg):
                self.rejected_telemetry += 1  # a corrupted or hostile packet: never into geometry
                if self.rejected_telemetry in (1, 10, 100, 1000):
                    log.warning("refused %d implausible %s message(s) (non-finite or out of range)",
                                self.rejected_telemetry, kind)
            elif kind == "LOCAL_POSITION_NED":
                st.position_ned = np.array([msg.x, msg.y, msg.z])
                st.velocity_ned = np.array([msg.vx, msg.vy, msg.vz])
                st.position_time = now
                st.boot_time_s = msg.time_boot_ms / 1000.0
            elif kind == "ATTITUDE":
                st.roll, st.pitch, st.yaw, st.yaw_rate = msg.roll, msg.pitch, msg.yaw, msg.yawspeed
                st.attitude_time = now
                age = now - st.position_time if st.position_time is not None else 0.0
                self.history.add(now, st.roll, st.pitch, st.yaw, st.position_ned + st.velocity_ned * age)
            elif kind == "GLOBAL_POSITION_INT":
                st.home_amsl_m = (msg.alt - msg.relative_alt) / 1000.0
            elif kind == "SYS_STATUS":
                st.prearm_ok = bool(msg.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)
                st.battery_pct = battery_percent(msg.battery_remaining)
            elif kind == "EXTENDED_SYS_STATE":
                st.landed = msg.landed_state == mav.MAV_LANDED_STATE_ON_GROUND

    def _gimbal_report(self, msg) -> None:
        """A gimbal report into the history, stamped as telemetry is (its time_boot_ms in lockstep
        when the autopilot sent it; a gimbal device has a boot clock of its own, and MOUNT_STATUS
        carries none: those are stamped when they arrive, or with their step's end)."""
        if msg.get_srcComponent() == self.target[1]:
            now = self._stamp(msg)
        elif self.clock.simulated and self._step_ms is not None:
            now = self._step_ms / 1000.0
        else:
            now = self.clock.now()
        attitude = parse_gimbal_message(msg)
        self.gimbal.add(now, attitude)
        if attitude is not None:
            self._gimbal_requests_left = 0

    def gimbal_at(self, t: float) -> GimbalAttitude | None:
        """The gimbal's attitude at time t on the link's clock (a frame's capture time), or None
        when no gimbal has reported within a second of t: the camera model's fixed mount then."""
        return self.gimbal.at(t)

    def _status_text(self, msg) -> None:
        """The autopilot's own words: kept, so that a refusal can be explained by the text that
        came with it (ArduPilot sends its reason just before the COMMAND_ACK)."""
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        text = text.rstrip("\x00")
        with self._lock:
            self._text_serial += 1
            self._texts.append((self._text_serial, int(msg.severity), text))
        log.debug("autopilot says (severity %d): %s", msg.severity, text)

    def _text_mark(self) -> int:
        with self._lock:
            return self._text_serial

    def _refusal_since(self, mark: int) -> str | None:
        """The newest arming refusal text ("PreArm: ...", "Arm: ...") received after `mark`."""
        with self._lock:
            texts = [t for serial, _, t in self._texts if serial > mark and t.startswith(("PreArm", "Arm"))]
        return texts[-1] if texts else None

    def _mode_name(self, custom: int) -> str:
        if self.autopilot == "px4":
            main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
            if main == PX4_AUTO:
                return {1: "READY", 2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RTL", 6: "LAND"}.get(sub, f"AUTO{sub}")
            return {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}.get(main, str(main))
        return {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND",
                16: "POSHOLD", 17: "BRAKE"}.get(custom, str(custom))

    def snapshot(self) -> VehicleState:
        with self._lock:
            return self.state.copy()

    def state_at(self, t: float) -> VehicleState:
        """The vehicle state with attitude and position interpolated to monotonic time t."""
        return state_at(self.snapshot(), self.history, t)

    # -- commands ----------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout: float = 5.0, tries: int = 10,
                while_waiting: Callable[[], None] | None = None) -> int:
        """COMMAND_LONG until its COMMAND_ACK, resent (confirmation counting up, as MAVSDK and ground
        stations do) every timeout/tries s: on a radio that loses 30% each way a command and its ACK
        both arrive only half the time, and three tries still failed one mission start in eight.
        `while_waiting` is called every 50 ms until the answer (PX4's OFFBOARD request: the setpoint
        stream it needs must not pause while the request and its resends are on their way)."""
        p = list(params) + [0.0] * (7 - len(params))
        next_call = -math.inf
        for attempt in range(tries):
            while not self._acks.empty():
                self._acks.get_nowait()
            self.conn.mav.command_long_send(*self.target, command, attempt, *p)
            end = self.clock.now() + timeout / tries
            while self.clock.now() < end:
                if while_waiting is not None and self.clock.now() >= next_call:
                    next_call = self.clock.now() + 0.05
                    while_waiting()
                ack = self._next_ack()
                if ack is not None and ack.command == command:
                    return int(ack.result)
        raise LinkError(f"no COMMAND_ACK for command {command} after {tries} tries")

    def _next_ack(self):
        """The next COMMAND_ACK, waiting a little on the clock for one."""
        if self.clock.simulated:
            # the simulator answers a command before its next step, so the answer is here after one
            # step: waiting that step first makes the command take the same simulated time every run
            self.clock.sleep(0.01)
            try:
                return self._acks.get_nowait()
            except queue.Empty:
                return None
        try:
            return self._acks.get(timeout=0.05)
        except queue.Empty:
            return None

    def request_streams(self) -> None:
        """Ask for the telemetry we use (ArduPilot sends none unasked; PX4 accepts the rates)."""
        for msg_id, hz in ((mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.telemetry_hz),
                           (mav.MAVLINK_MSG_ID_ATTITUDE, self.telemetry_hz), (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5),
                           (mav.MAVLINK_MSG_ID_SYS_STATUS, 2), (mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2)):
            try:
                self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz, timeout=1.5)
            except LinkError:
                log.warning("no answer to SET_MESSAGE_INTERVAL for message %d", msg_id)
        self._gimbal_requests_left = GIMBAL_REQUEST_TRIES if self.gimbal.reports == 0 else 0
        self._request_gimbal_streams()

    def _request_gimbal_streams(self) -> None:
        """GIMBAL_DEVICE_ATTITUDE_STATUS (PX4, ArduPilot 4.3+) and MOUNT_STATUS (ArduPilot 4.2 and
        older) at GIMBAL_HZ, without waiting for the answers (see the module's notes)."""
        self._gimbal_requests_left -= 1
        ids = [mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS]
        if self.autopilot == "ardupilot":
            ids.append(mav.MAVLINK_MSG_ID_MOUNT_STATUS)
        for msg_id in ids:
            try:
                self.conn.mav.command_long_send(*self.target, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                                1e6 / GIMBAL_HZ, 0, 0, 0, 0, 0)
            except OSError:
                pass

    def connect(self, timeout: float = 30.0) -> VehicleState:
        end = self.clock.now() + timeout
        while self.clock.now() < end:
            if self.snapshot().last_heartbeat is not None:
                break
            self.clock.sleep(0.05)
        else:
            raise LinkError(f"no autopilot heartbeat on {self.url} within {timeout:.0f} s")
        self.request_streams()
        return self.snapshot()

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Until the autopilot reports itself ready for a position-controlled flight.

        ArduPilot: its pre-arm bit covers the GPS/EKF checks only in a mode that needs a position
        (in STABILIZE it is set long before arming is possible), and it accepts any mode while
        disarmed, so the link puts it in GUIDED and waits for the bit there, setting GUIDED again
        whenever the heartbeat shows another mode (the end of its boot forces STABILIZE). The bit
        and the heartbeat arrive apart, so this is a good estimate, not a promise:
        `arm_and_takeoff` still retries a refused arming."""
        end = self.clock.now() + timeout
        next_mode_request = -math.inf
        while self.clock.now() < end:
            st = self.snapshot()
            if st.position_time is not None:
                if self.autopilot == "px4":
                    if st.prearm_ok:
                        return
                elif st.custom_mode != AP_GUIDED:
                    if self.clock.now() >= next_mode_request:
                        next_mode_request = self.clock.now() + 1.0  # the heartbeat shows it within 1 s
                        self._set_ap_mode(AP_GUIDED)
                elif st.prearm_ok:
                    return
            self.clock.sleep(0.5)
        raise LinkError(f"autopilot not ready to arm within {timeout:.0f} s")

    def _set_ap_mode(self, mode: int) -> int:
        return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def _set_px4_mode(self, main: int, sub: int = 0, while_waiting: Callable[[], None] | None = None) -> int:
        return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub,
                            while_waiting=while_waiting)

    def _try_arm(self) -> str | None:
        """One arming attempt (ArduPilot: in GUIDED, set just before); None once armed. Refusals
        that readiness can end (FAILED, TEMPORARILY_REJECTED, and a GUIDED that wants a position
        first) are returned for a retry; any other answer to the arming ends the attempt at once."""
        if self.autopilot == "ardupilot":
            result = self._set_ap_mode(AP_GUIDED)
            if result != mav.MAV_RESULT_ACCEPTED:
                return f"GUIDED refused (MAV_RESULT {result})"
        mark = self._text_mark()
        result = self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if result == mav.MAV_RESULT_ACCEPTED:
            return None
        if result in (mav.MAV_RESULT_FAILED, mav.MAV_RESULT_TEMPORARILY_REJECTED):
            self._last_refusal = self._refusal_since(mark)
            return f"MAV_RESULT {result}"
        reason = self._refusal_since(mark)
        raise LinkError(f"arming refused (MAV_RESULT {result})" + (f": {reason}" if reason else ""))

    def arm_and_takeoff(self, altitude_m: float, timeout: float = 60.0, arm_timeout: float = 30.0) -> None:
        """Arm (retrying refusals for up to `arm_timeout`), take off, and wait for the altitude.
        ArduPilot takes off only in GUIDED, and arming may have happened in STABILIZE (the end of
        its boot forces it between two commands), so GUIDED is set once more, while armed."""
        self._last_refusal = None
        arm_when_ready(self, self._try_arm, lambda: self._last_refusal, arm_timeout)
        if self.autopilot == "ardupilot":
            result = self._set_ap_mode(AP_GUIDED)
            if result != mav.MAV_RESULT_ACCEPTED:
                raise LinkError(f"ArduPilot refused GUIDED after arming (MAV_RESULT {result})")
        if self.autopilot == "px4":
            home = self.snapshot().home_amsl_m
            target_amsl = (home if home is not None else 0.0) + altitude_m
            result = self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, target_amsl)
        else:
            result = self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)
        if result != mav.MAV_RESULT_ACCEPTED:
            raise LinkError(f"takeoff refused (MAV_RESULT {result})")
        wait_for_altitude(self, altitude_m, timeout, since=self.clock.now())

    def start_follow(self) -> None:
        """PX4: stream setpoints, then OFFBOARD. ArduPilot: GUIDED (setpoints only once airborne)."""
        if self.autopilot == "px4":
            # PX4 refuses OFFBOARD (TEMPORARILY_REJECTED) until a setpoint stream has arrived; on a
            # lossy link that takes longer: keep streaming and ask again, to a deadline
            end = self.clock.now() + 5.0
            while True:
                for _ in range(10):
                    self.send_velocity(0.0, 0.0, 0.0, 0.0)
                    self.clock.sleep(0.05)
                # streaming on while the request is answered: a lost request or answer costs a 0.5 s
                # resend, after which PX4 (and the simulator) would find the stream stale again
                result = self._set_px4_mode(PX4_OFFBOARD, while_waiting=lambda: self.send_velocity(0.0, 0.0, 0.0, 0.0))
                if result != mav.MAV_RESULT_TEMPORARILY_REJECTED or self.clock.now() > end:
                    break
        else:
            result = self._set_ap_mode(AP_GUIDED)
        if result != mav.MAV_RESULT_ACCEPTED:
            raise LinkError(f"the autopilot refused the follow mode (MAV_RESULT {result})")
        # hold still (and keep PX4's offboard stream alive) until the heartbeat confirms the mode,
        # so that the first look at the mode is not mistaken for an operator takeover
        end = self.clock.now() + 5.0
        while self.clock.now() < end:
            if self.follow_mode_active():
                return
            if self.autopilot == "px4":
                self.send_velocity(0.0, 0.0, 0.0, 0.0)
            self.clock.sleep(0.05)
        raise LinkError("the autopilot accepted the follow mode but its heartbeat never showed it")

    def follow_mode_active(self, state: VehicleState | None = None) -> bool:
        st = state or self.snapshot()
        if self.autopilot == "px4":
            return (st.custom_mode >> 16) & 0xFF == PX4_OFFBOARD
        return st.custom_mode == AP_GUIDED

    def companion_mode_active(self, state: VehicleState | None = None) -> bool:
        """A mode the companion itself puts the vehicle in: PX4 takeoff, Hold (where PX4 goes after
        the takeoff, and the companion's hold), OFFBOARD; ArduPilot GUIDED, BRAKE (its hold). Any
        other mode is the operator's (or an autopilot failsafe's, RTL or LAND)."""
        st = state or self.snapshot()
        if self.autopilot == "px4":
            main, sub = (st.custom_mode >> 16) & 0xFF, (st.custom_mode >> 24) & 0xFF
            return main == PX4_OFFBOARD or (main == PX4_AUTO and sub in (PX4_TAKEOFF, PX4_LOITER))
        return st.custom_mode in (AP_GUIDED, AP_BRAKE)

    def send_velocity(self, north: float, east: float, down: float, yaw_rate: float) -> None:
        values = (north, east, down, yaw_rate)
        if not all(math.isfinite(v) for v in values):
            raise LinkError(f"refusing a non-finite setpoint {values}")  # never reaches the wire
        self.conn.mav.set_position_target_local_ned_send(0, *self.target, mav.MAV_FRAME_LOCAL_NED,
                                                         VELOCITY_YAW_RATE_MASK, 0, 0, 0, north, east, down,
                                                         0, 0, 0, 0, yaw_rate)
        self.sent_setpoints += 1

    def hold(self) -> int:
        """Stop and stay: PX4 AUTO.LOITER (Hold); ArduPilot BRAKE.

        Not ArduPilot LOITER: LOITER follows the pilot's throttle stick, which rests at the
        bottom when nobody holds it (SITL's RC3 is 1000), so the vehicle sinks at the pilot's
        descent rate and lands. BRAKE holds position and altitude by itself, is what MAVSDK's
        Hold maps to on ArduPilot (both links then agree), and unlike GUIDED with a zero
        velocity it leaves the companion's follow mode, so the hold cannot be mistaken for
        following nor undone by a late setpoint."""
        return self._set_px4_mode(PX4_AUTO, PX4_LOITER) if self.autopilot == "px4" else self._set_ap_mode(AP_BRAKE)

    def return_home(self) -> int:
        return self.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) if self.autopilot == "px4" else self._set_ap_mode(AP_RTL)

    def land(self) -> int:
        return self.command(mav.MAV_CMD_NAV_LAND) if self.autopilot == "px4" else self._set_ap_mode(AP_LAND)

    def send_raw(self, message) -> None:
        self.conn.mav.send(message)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        g = self.gimbal
        if g.reports or g.refused:
            log.info("gimbal: %d reports (%d refused); geometry used it for %d frames, the fixed mount for %d",
                     g.reports, g.refused, g.used, g.fallbacks)
        if self.signing is not None:
            self.signing.log_summary()
        try:
            self.conn.close()
        except OSError:
            pass
