"""The embedded autopilot: a separate process that speaks MAVLink 2 on UDP or TCP the way PX4
SITL or ArduPilot SITL does, so MAVSDK and pymavlink clients fly it unchanged.

Defaults follow the real SITLs (the PX4 and ArduPilot SITL port docs, and what PX4 main with
SIH and ArduCopter 4.7-dev SITL were seen to do): PX4 sends to UDP
127.0.0.1:14540 (a client listens with udpin://0.0.0.0:14540) and streams telemetry at once;
ArduPilot serves TCP 5760 and sends only HEARTBEAT until a client asks for messages with
MAV_CMD_SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM. Simulated time can run faster than wall
time (`speed`); every rate and timeout is in simulated time, as in SITL.

In lockstep (`lockstep=True`) simulated time does not follow the wall clock at all: it advances
one physics step at a time, and only as far as every lockstep client has allowed. A client takes
part by sending SYSTEM_TIME with `time_unix_usec` = 0 and `time_boot_ms` = the time it allows (a
ground station's SYSTEM_TIME carries its wall time and is no allowance); the simulator steps to
the smallest time allowed by its lockstep links and answers each of them, when its time has
reached that link's allowance, with its own SYSTEM_TIME (`time_boot_ms` = simulated time), the
marker after which a client has everything the step sent. Until the first allowance arrives the
simulator sits at time 0 and sends a HEARTBEAT twice a wall second, so that UDP clients can learn
its address. Other links (a ground station) are served as usual, at simulated rates.

With a gimbal (`SimConfig.gimbal`, sim_bridge/gimbal.py) the vehicle carries a stabilised camera
gimbal: PX4 streams GIMBAL_DEVICE_ATTITUDE_STATUS unasked, ArduPilot sends MOUNT_STATUS when asked,
and both take MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW (ArduPilot MAV_CMD_DO_MOUNT_CONTROL too). The
camera bridge renders from the orientation those reports give.
"""

from __future__ import annotations

import json
import logging
import math
import os
import select
import signal
import socket
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from companion.mavlink_signing import SigningConfig, enable_signing  # noqa: E402

from .autopilot import ArduCopter, Behaviour, decode_setpoint, make_personality  # noqa: E402
from .gimbal import MAV_MOUNT_MODE_MAVLINK_TARGETING, GimbalConfig, SimGimbal, quaternion_from_euler  # noqa: E402
from .physics import Multicopter, VehicleLimits  # noqa: E402

log = logging.getLogger(__name__)

EARTH_RADIUS = 6378137.0
DEFAULT_URLS = {"px4": ["udpout:127.0.0.1:14540"], "ardupilot": ["tcpin:0.0.0.0:5760"]}
DEFAULT_HOME = {"px4": (47.397742, 8.545594, 488.0), "ardupilot": (-35.363261, 149.165230, 584.0)}

M = mav  # message and enum ids
PX4_DEFAULT_STREAMS_HZ = {
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0, M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20.0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0, M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
}
# REQUEST_DATA_STREAM groups as ArduPilot maps them.
DATA_STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: [M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT],
    M.MAV_DATA_STREAM_POSITION: [M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED],
    M.MAV_DATA_STREAM_EXTRA1: [M.MAVLINK_MSG_ID_ATTITUDE],
    M.MAV_DATA_STREAM_EXTRA2: [M.MAVLINK_MSG_ID_VFR_HUD],
    M.MAV_DATA_STREAM_EXTRA3: [M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                               M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_MOUNT_STATUS],
    M.MAV_DATA_STREAM_RC_CHANNELS: [M.MAVLINK_MSG_ID_RC_CHANNELS],
}
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_AHRS)


@dataclass
class SimConfig:
    autopilot: str = "px4"
    urls: list[str] = field(default_factory=list)
    speed: float = 1.0
    seed: int = 0
    physics_hz: float = 100.0
    boot_time_s: float | None = None
    home: tuple[float, float, float] | None = None
    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sysid: int = 1
    compid: int = 1
    lockstep: bool = False
    # a lockstep client silent this long (wall seconds) is no longer waited for: one that left for
    # good (a companion that exited, its camera link still counted) would hold simulated time for
    # ever; long enough that a slow first frame (a compiled model's warm-up) never trips it
    lockstep_silence_s: float = 60.0
    # simulated time starts only once this many links have joined lockstep. A companion with two
    # lockstep links (vehicle and camera) joins with the one that first hears the simulator; had
    # time started with that one, the other's stream requests would land a step later on some
    # runs and shift its telemetry, so the same seed would fly differently on a busy machine
    lockstep_clients: int = 1
    setpoint_log: str | None = None  # a JSON line appended for every velocity setpoint received (what the vehicle got)
    signing: SigningConfig | None = None  # MAVLink 2 signing on every link: unsigned packets are dropped
    gimbal: GimbalConfig | None = None  # a stabilised camera gimbal that reports its attitude; None: none

    def resolved_urls(self) -> list[str]:
        return self.urls or list(DEFAULT_URLS[self.autopilot])

    def resolved_home(self) -> tuple[float, float, float]:
        return self.home or DEFAULT_HOME[self.autopilot]


class Link:
    """One MAVLink endpoint with its own message intervals (as each SITL link has), and with
    signing its own signing state (per-stream timestamps), as each channel of an autopilot has."""

    def __init__(self, url: str, sysid: int, compid: int, streams_hz: dict[int, float],
                 signing: SigningConfig | None = None) -> None:
        self.url = url
        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid, autoreconnect=True)
        # what fails the signature check arrives as BAD_DATA, which poll() drops (and never routes)
        self.signing = enable_signing(self.conn, signing, f"simulator link {url}")
        self.intervals: dict[int, float] = {mid: 1.0 / hz for mid, hz in streams_hz.items()}
        self.next_due: dict[int, float] = {}
        self.requested: set[int] = set()  # streams whose rate this link's client has set
        self.bad_packets = 0
        self.lockstep_allowed_ms: int | None = None  # set once the client takes part in lockstep
        self.lockstep_answered_ms = -1
        self.last_heard_wall = -math.inf  # monotonic wall time of the last message from the client

    def set_rate(self, msg_id: int, interval_s: float | None) -> None:
        # the same rate asked for again by this link (a client resending its request) keeps the
        # stream's phase: restarting it would make its timing depend on when the resend arrived
        if interval_s is not None and msg_id in self.requested and self.intervals.get(msg_id) == interval_s:
            return
        self.requested.add(msg_id)
        if interval_s is None:
            self.intervals.pop(msg_id, None)
        else:
            self.intervals[msg_id] = interval_s
        self.next_due.pop(msg_id, None)


def _ack_at_once(conn: Any) -> None:
    """Acknowledge what a TCP client sent without the kernel's delayed ACK (Linux TCP_QUICKACK,
    which lasts only until the next receive, hence once after each batch read). A client that sends small packets
    with Nagle's algorithm on (MAVSDK's TCP connection) holds each one until the previous is
    acknowledged; with the ACK delayed up to 40 ms, a lockstep ArduPilot flight through MAVSDK ran
    at about real time (a 20 s follow in 25 s of wall time) instead of in 3 s."""
    port = getattr(conn, "port", None)
    if port is None or not hasattr(socket, "TCP_QUICKACK") or getattr(port, "type", None) != socket.SOCK_STREAM:
        return
    try:
        port.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)
    except OSError:  # closed meanwhile: the next receive says so
        pass


class VehicleSimulator:
    def __init__(self, config: SimConfig) -> None:
        self.cfg = config
        wind = config.wind_ned
        # ArduPilot sinks faster under a pilot's stick (PILOT_SPEED_DN) than in its own modes; the
        # personality limits each mode, so the airframe's own limit is set above both
        descent = {"max_descent_speed": 5.0} if config.autopilot == "ardupilot" else {}
        limits = VehicleLimits(drag=0.3 if any(wind) else 0.0, **descent)
        self.vehicle = Multicopter(limits, wind)
        self.autopilot = make_personality(config.autopilot, self.vehicle, config.boot_time_s)
        self.gimbal = SimGimbal(config.gimbal) if config.gimbal is not None else None
        self.home = config.resolved_home()
        self.now = 0.0  # simulated seconds since boot (steps x dt, so that it never drifts)
        self.steps = 0
        self.rng = np.random.default_rng(config.seed)
        self.params: dict[str, float] = self._default_params()
        default_streams = PX4_DEFAULT_STREAMS_HZ if config.autopilot == "px4" else {}
        if self.gimbal is not None and config.autopilot == "px4":  # PX4 streams its gimbal's attitude unasked
            default_streams = default_streams | {M.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: config.gimbal.report_hz}
        self.links = [Link(u, config.sysid, config.compid, default_streams, config.signing)
                      for u in config.resolved_urls()]
        self._setpoint_log = open(config.setpoint_log, "a") if config.setpoint_log else None
        self.running = False
        if not 1 <= config.lockstep_clients <= len(self.links):
            raise ValueError(f"lockstep_clients must be between 1 and the number of links ({len(self.links)}), "
                             f"got {config.lockstep_clients}")
        self._lockstep_started = False  # lockstep: set once lockstep_clients links have joined
        self._last_heartbeat = -math.inf
        self._events_seen = 0
        self.battery_pct = 100.0  # the embedded battery model: see _drain_battery
        self.senders: dict[int, Callable[[Link], None]] = {
            M.MAVLINK_MSG_ID_SYS_STATUS: self._send_sys_status, M.MAVLINK_MSG_ID_SYSTEM_TIME: self._send_system_time,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._send_gps, M.MAVLINK_MSG_ID_ATTITUDE: self._send_attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._send_attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._send_local_position,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._send_global_position,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._send_home, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._send_ext_state,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._send_battery, M.MAVLINK_MSG_ID_VFR_HUD: self._send_vfr_hud,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._send_autopilot_version,
            M.MAVLINK_MSG_ID_HEARTBEAT: self._send_heartbeat, M.MAVLINK_MSG_ID_RC_CHANNELS: self._send_rc_channels,
        }
        if self.gimbal is not None:  # the report each autopilot sends (ArduPilot as 4.2 did)
            if config.autopilot == "px4":
                self.senders[M.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS] = self._send_gimbal_status
            else:
                self.senders[M.MAVLINK_MSG_ID_MOUNT_STATUS] = self._send_mount_status

    def _default_params(self) -> dict[str, float]:
        # the battery model's two parameters, on both personalities, as PX4 SITL names them:
        # SIM_BAT_DRAIN s to drain 100% while armed, SIM_BAT_MIN_PCT the level it stops at
        battery = {"SIM_BAT_DRAIN": 60.0, "SIM_BAT_MIN_PCT": 50.0}
        if self.cfg.autopilot == "px4":
            return battery | {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5.0, "MIS_TAKEOFF_ALT": 2.5, "MPC_XY_VEL_MAX": 12.0,
                    "RTL_RETURN_ALT": 30.0, "NAV_DLL_ACT": 0.0, "COM_RC_IN_MODE": 4.0, "COM_DISARM_PRFLT": 10.0}
        return battery | {"GUID_TIMEOUT": 3.0, "WPNAV_SPEED": 1000.0, "RTL_ALT": 1500.0, "LAND_SPEED": 50.0,
                "DISARM_DELAY": 10.0, "FENCE_ENABLE": 0.0, "SYSID_THISMAV": float(self.cfg.sysid),
                "PILOT_SPEED_UP": 250.0, "PILOT_SPEED_DN": 0.0, "THR_DZ": 100.0, "WPNAV_SPEED_DN": 150.0,
                "RC_OVERRIDE_TIME": 3.0, "SYSID_MYGCS": 255.0}

    def _apply_params(self) -> None:
        ap, p = self.autopilot, self.params
        if self.cfg.autopilot == "px4":
            ap.offboard_loss_s = p["COM_OF_LOSS_T"]
            ap.rtl_altitude = p["RTL_RETURN_ALT"]
            ap.disarm_delay_s = p["COM_DISARM_PRFLT"]
        else:
            ap.guid_timeout_s = p["GUID_TIMEOUT"]
            ap.rtl_altitude = p["RTL_ALT"] / 100.0
            ap.land_speed = p["LAND_SPEED"] / 100.0
            ap.disarm_delay_s = p["DISARM_DELAY"]
            ap.pilot_speed_up = max(p["PILOT_SPEED_UP"], 0.0) / 100.0
            ap.pilot_speed_dn = (p["PILOT_SPEED_DN"] if p["PILOT_SPEED_DN"] > 0 else p["PILOT_SPEED_UP"]) / 100.0
            ap.throttle_deadzone = min(max(p["THR_DZ"], 0.0), 300.0)
            ap.wpnav_speed_dn = max(p["WPNAV_SPEED_DN"], 10.0) / 100.0
            ap.rc_override_time_s = p["RC_OVERRIDE_TIME"]

    # -- geometry ----------------------------------------------------------------------------
    def global_position(self) -> tuple[float, float, float]:
        lat0, lon0, alt0 = self.home
        n, e, d = self.vehicle.state.position_ned
        lat = lat0 + math.degrees(n / EARTH_RADIUS)
        lon = lon0 + math.degrees(e / (EARTH_RADIUS * math.cos(math.radians(lat0))))
        return lat, lon, alt0 - d

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.now * 1000)) & 0xFFFFFFFF

    # -- main loop ---------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> None:
        self.running = True
        dt = 1.0 / self.cfg.physics_hz
        wall_start = time.monotonic()
        pace = "lockstep" if self.cfg.lockstep else f"speed x{self.cfg.speed:g}"
        log.info("%s simulator up on %s (%s, armable after %.0f s simulated)", self.cfg.autopilot,
                 ", ".join(link.url for link in self.links), pace, self.autopilot.boot_time_s)
        try:
            while self.running and (duration_s is None or self.now < duration_s):
                self.poll()
                if self.cfg.lockstep:
                    if not self._lockstep_may_step():
                        self._lockstep_idle()
                        continue
                    self.step(dt)
                    self.stream()
                    self._lockstep_answer()
                    continue
                self.step(dt)
                self.stream()
                delay = wall_start + self.now / self.cfg.speed - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        finally:
            for link in self.links:
                if link.signing is not None:
                    link.signing.log_summary()
                try:
                    link.conn.close()
                except OSError:
                    pass
            if self._setpoint_log is not None:
                self._setpoint_log.close()
            log.info("simulator stopped at t=%.1f s", self.now)

    # -- lockstep ----------------------------------------------------------------------------
    @property
    def now_ms(self) -> int:
        return int(round(self.now * 1000.0))

    def _lockstep_links(self) -> list[Link]:
        silence = self.cfg.lockstep_silence_s
        now = time.monotonic()
        for link in self.links:
            if link.lockstep_allowed_ms is not None and now - link.last_heard_wall > silence:
                log.warning("lockstep: nothing heard on %s for %.0f s: simulated time no longer waits for it "
                            "(its next allowance takes it back)", link.url, silence)
                link.lockstep_allowed_ms = None
        return [link for link in self.links if link.lockstep_allowed_ms is not None]

    def _lockstep_may_step(self) -> bool:
        links = self._lockstep_links()
        if not self._lockstep_started:
            if len(links) < self.cfg.lockstep_clients:
                return False  # the others have not heard us yet: time waits for all of them
            self._lockstep_started = True
        return bool(links) and self.now_ms < min(link.lockstep_allowed_ms for link in links)

    def _lockstep_answer(self) -> None:
        """Close the step for each lockstep link whose allowance the simulated time has reached."""
        for link in self._lockstep_links():
            if self.now_ms >= link.lockstep_allowed_ms and link.lockstep_answered_ms < link.lockstep_allowed_ms:
                link.lockstep_answered_ms = link.lockstep_allowed_ms
                self._safe_send(link, self._send_lockstep_marker)

    def _lockstep_idle(self) -> None:
        """Nothing may move: answer what can be answered, and wait for a client's next message."""
        self._lockstep_answer()
        joined = self._lockstep_links()
        if (not joined or not self._lockstep_started) \
                and time.monotonic() - getattr(self, "_discovery_sent", -math.inf) > 0.5:
            self._discovery_sent = time.monotonic()  # UDP clients learn our address from this
            for link in self.links:
                if link not in joined:
                    self._safe_send(link, self._send_heartbeat)
        if time.monotonic() - getattr(self, "_idle_logged", -math.inf) > 2.0:
            self._idle_logged = time.monotonic()
            log.debug("lockstep: waiting at t=%d ms; allowed %s, answered %s", self.now_ms,
                      [link.lockstep_allowed_ms for link in self.links],
                      [link.lockstep_answered_ms for link in self.links])
        fds = [fd for fd in (getattr(link.conn, "fd", None) for link in self.links) if isinstance(fd, int) and fd >= 0]
        if fds:
            try:
                select.select(fds, [], [], 0.05)
            except (OSError, ValueError):
                time.sleep(0.001)
        else:
            time.sleep(0.001)

    def _send_lockstep_marker(self, link: Link) -> None:
        link.conn.mav.system_time_send(self._unix_usec(), self.time_boot_ms)

    def _unix_usec(self) -> int:
        if self.cfg.lockstep:  # deterministic: a fixed epoch plus simulated time
            return 1_767_225_600_000_000 + int(round(self.now * 1e6))
        return int(time.time() * 1e6)

    def stop(self, *_: Any) -> None:
        self.running = False

    def step(self, dt: float) -> None:
        ap = self.autopilot
        ap.watchdog(self.now)
        command = ap.command(self.now)
        airborne, sink_rate = self.vehicle.state.position_ned[2] < 0.0, float(self.vehicle.state.velocity_ned[2])
        self.vehicle.step(dt, command, ap.armed)
        if self.gimbal is not None:
            self.gimbal.step(dt, self.vehicle.state.yaw)
        if isinstance(ap, ArduCopter) and airborne and self.vehicle.state.position_ned[2] >= 0.0 and sink_rate > 0.1:
            ap.say(ap.SEVERITY_INFO, f"SIM Hit ground at {sink_rate:.2f} m/s")  # as ArduPilot SITL reports it
        ap.after_step(self.now)
        self._drain_battery(dt)
        self.steps += 1
        self.now = self.steps * dt
        self._send_texts()
        while self._events_seen < len(ap.events):
            log.info("t=%.1f %s", self.now, ap.events[self._events_seen])
            self._events_seen += 1

    def _send_texts(self) -> None:
        """The autopilot's STATUSTEXTs go to every link, as ArduPilot sends them on all its channels."""
        texts = getattr(self.autopilot, "texts", None)
        while texts:
            severity, text = texts.pop(0)
            for link in self.links:
                self._safe_send(link, lambda lk, s=severity, t=text: lk.conn.mav.statustext_send(s, t.encode()[:50]))

    def poll(self) -> None:
        for link in self.links:
            received = False
            for _ in range(200):
                try:
                    msg = link.conn.recv_msg()
                except (OSError, ValueError) as exc:  # a reset TCP peer, an unparsable datagram
                    log.debug("receive error on %s: %s", link.url, exc)
                    break
                if msg is None:
                    break
                received = True
                link.last_heard_wall = time.monotonic()
                if msg.get_type() == "BAD_DATA":
                    link.bad_packets += 1
                    continue
                try:
                    self.route(link, msg)
                    self.handle(link, msg)
                except Exception as exc:  # malformed fields must never stop the vehicle
                    log.warning("ignored %s from %s: %s", msg.get_type(), link.url, exc)
            if received:
                _ack_at_once(link.conn)

    def stream(self) -> None:
        if self.now - self._last_heartbeat >= 1.0:
            self._last_heartbeat = self.now
            for link in self.links:
                self._safe_send(link, self._send_heartbeat)
        for link in self.links:
            for msg_id, interval in list(link.intervals.items()):
                due = link.next_due.get(msg_id, self.now)
                if self.now + 1e-9 >= due:
                    link.next_due[msg_id] = max(due + interval, self.now)
                    sender = self.senders.get(msg_id)
                    if sender:
                        self._safe_send(link, sender)

    @staticmethod
    def _safe_send(link: Link, sender: Callable[[Link], None]) -> None:
        try:
            sender(link)
        except OSError as exc:  # nobody listening yet, a TCP client gone
            log.debug("send on %s failed: %s", link.url, exc)

    # -- incoming ----------------------------------------------------------------------------
    def route(self, source: Link, msg) -> None:
        """Forward what is not for the autopilot alone to the other links, as PX4 (MAV_x_FORWARD)
        and ArduPilot route between their MAVLink ports: a ground station then reaches the
        companion (camera tracking commands) and sees its heartbeat and tracking status."""
        if len(self.links) < 2 or (self.cfg.lockstep and msg.get_type() == "SYSTEM_TIME"
                                   and int(msg.time_unix_usec) == 0):
            return
        ts = getattr(msg, "target_system", None)
        tc = getattr(msg, "target_component", None)
        if ts == self.cfg.sysid and tc == self.cfg.compid:
            return
        buf = msg.get_msgbuf()
        for link in self.links:
            if link is not source:
                try:
                    link.conn.write(buf)
                except OSError:
                    pass

    def _log_setpoint(self, link: Link, msg, accepted: bool) -> None:
        """Record what arrived, as it arrived (the message's own frame and fields), so a check of
        the companion's setpoints looks at the autopilot's side of the wire."""
        if self._setpoint_log is None:
            return
        row = {"t": round(self.now, 4), "mono": time.monotonic(), "link": self.links.index(link),
               "frame": int(msg.coordinate_frame), "type_mask": int(msg.type_mask),
               "v": [_json_float(msg.vx), _json_float(msg.vy), _json_float(msg.vz)],
               "yaw_rate": _json_float(msg.yaw_rate), "accepted": bool(accepted)}
        self._setpoint_log.write(json.dumps(row) + "\n")
        self._setpoint_log.flush()

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.cfg.sysid) and tc in (0, self.cfg.compid)

    def handle(self, link: Link, msg) -> None:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_us(msg):
                self._command(link, msg, kind)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_us(msg):
                sp = decode_setpoint(msg, self.now, self.vehicle)
                accepted = sp is not None and self.autopilot.accept_setpoint(sp)
                if accepted:
                    self.autopilot.on_setpoint(sp, self.now)
                self._log_setpoint(link, msg, accepted)
        elif kind == "SET_MODE":
            if msg.target_system in (0, self.cfg.sysid):
                result = self.autopilot.set_mode_from_custom(int(msg.custom_mode), self.now) \
                    if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else M.MAV_RESULT_UNSUPPORTED
                if isinstance(self.autopilot, ArduCopter):
                    self._ack(link, M.MAVLINK_MSG_ID_SET_MODE, result, msg)
        elif kind == "RC_CHANNELS_OVERRIDE":
            if isinstance(self.autopilot, ArduCopter) and msg.target_system in (0, self.cfg.sysid) \
                    and msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):  # only from its own GCS
                self._rc_override(int(msg.chan3_raw))
        elif kind == "REQUEST_DATA_STREAM":
            if msg.target_system in (0, self.cfg.sysid):
                self._data_stream(link, msg)
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if self._for_us(msg):
                self._param(link, msg, kind)
        elif kind == "SYSTEM_TIME" and self.cfg.lockstep and int(msg.time_unix_usec) == 0:
            # a lockstep allowance (a ground station's SYSTEM_TIME carries its wall time: not one)
            allowed = int(msg.time_boot_ms)
            if link.lockstep_allowed_ms is None or allowed > link.lockstep_allowed_ms:
                link.lockstep_allowed_ms = allowed
            if self.now_ms >= allowed:  # already there (a client joining late): answer at once
                link.lockstep_answered_ms = max(link.lockstep_answered_ms, allowed)
                self._safe_send(link, self._send_lockstep_marker)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                link.conn.mav.timesync_send(int(self.now * 1e9), msg.ts1)

    def _rc_override(self, throttle_us: int) -> None:
        """RC3 of an RC_CHANNELS_OVERRIDE: 0 releases the channel, UINT16_MAX leaves it as it is."""
        if throttle_us == 0:
            self.autopilot.rc_override(None, self.now)
        elif throttle_us != 0xFFFF:
            self.autopilot.rc_override(min(max(throttle_us, 800), 2200), self.now)

    def _ack(self, link: Link, command: int, result: int, msg) -> None:
        self._send_texts()  # a refusal's reason comes before its answer, as ArduPilot sends them
        link.conn.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _command(self, link: Link, msg, kind: str) -> None:
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if kind == "COMMAND_LONG":
            p += [msg.param5, msg.param6, msg.param7]
        else:
            p += [msg.x / 1e7, msg.y / 1e7, msg.z]
        try:
            result = self._execute(link, cmd, p)
        except (ValueError, OverflowError, struct.error) as exc:  # NaN/inf where an integer goes, ids too large
            log.debug("command %d refused: %s", cmd, exc)
            result = M.MAV_RESULT_DENIED  # refused and said so, as the autopilots answer a bad parameter
        log.debug("command %d %s from %d/%d -> result %d", cmd, [round(v, 3) for v in p], msg.get_srcSystem(),
                  msg.get_srcComponent(), result)
        self._ack(link, cmd, result, msg)

    def _execute(self, link: Link, cmd: int, p: list[float]) -> int:
        ap, now = self.autopilot, self.now
        px4 = self.cfg.autopilot == "px4"
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                return M.MAV_RESULT_ACCEPTED if ap.armed else ap.arm_request(now)
            if ap.armed and not self.vehicle.state.on_ground and int(p[1]) != 21196:
                return M.MAV_RESULT_DENIED  # in the air: only a forced disarm
            ap.disarm("commanded")
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            default = self.params.get("MIS_TAKEOFF_ALT", 2.5)
            return ap.takeoff(float(p[6]), now, home_alt=self.home[2], default_alt=default)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            return ap.set_mode(int(p[0]), int(p[1]), int(p[2]), now)
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ap.set_mode_from_custom((4 << 16) | (5 << 24) if px4 else ArduCopter.RTL, now)
        if cmd == M.MAV_CMD_NAV_LAND:
            return ap.set_mode_from_custom((4 << 16) | (6 << 24) if px4 else ArduCopter.LAND, now)
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            return ap.set_mode_from_custom((4 << 16) | (3 << 24) if px4 else ArduCopter.LOITER, now)
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(p[0]), float(p[1])
            if msg_id not in self.senders:
                return M.MAV_RESULT_DENIED
            if interval_us < 0:
                link.set_rate(msg_id, None)
            elif interval_us == 0:
                default = PX4_DEFAULT_STREAMS_HZ.get(msg_id) if px4 else None
                link.set_rate(msg_id, 1.0 / default if default else None)
            else:
                link.set_rate(msg_id, interval_us / 1e6)
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            interval = link.intervals.get(int(p[0]))
            link.conn.mav.message_interval_send(int(p[0]), int(interval * 1e6) if interval else -1)
            return M.MAV_RESULT_ACCEPTED
        if cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION if cmd != M.MAV_CMD_REQUEST_MESSAGE else int(p[0])
            sender = self.senders.get(msg_id)
            if sender is None:
                return M.MAV_RESULT_UNSUPPORTED
            self._safe_send(link, sender)
            return M.MAV_RESULT_ACCEPTED
        if cmd in (M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_SET_HOME):
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW and self.gimbal is not None:
            if int(p[6]) not in (0, 1):  # param7: the gimbal device id (0: all); this vehicle has one
                return M.MAV_RESULT_DENIED
            return M.MAV_RESULT_ACCEPTED if self.gimbal.command(float(p[0]), float(p[1]), int(p[4])) \
                else M.MAV_RESULT_DENIED
        if cmd == M.MAV_CMD_DO_MOUNT_CONTROL and self.gimbal is not None and not px4:
            # ArduPilot: param1 pitch, param3 yaw (body frame) in degrees, param7 the mount mode
            if int(p[6]) != MAV_MOUNT_MODE_MAVLINK_TARGETING:
                return M.MAV_RESULT_UNSUPPORTED
            return M.MAV_RESULT_ACCEPTED if self.gimbal.command(float(p[0]), float(p[2]), 0) else M.MAV_RESULT_FAILED
        return M.MAV_RESULT_UNSUPPORTED

    def _data_stream(self, link: Link, msg) -> None:
        streams = list(DATA_STREAMS) if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else [msg.req_stream_id]
        for stream in streams:
            for msg_id in DATA_STREAMS.get(stream, []):
                if msg.start_stop and msg.req_message_rate > 0:
                    link.set_rate(msg_id, 1.0 / msg.req_message_rate)
                else:
                    link.set_rate(msg_id, None)

    def _param(self, link: Link, msg, kind: str) -> None:
        names = sorted(self.params)
        if kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(names):
                self._send_param(link, name, i, len(names))
            return
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if kind == "PARAM_REQUEST_READ" and msg.param_index >= 0:
            if msg.param_index < len(names):
                self._send_param(link, names[msg.param_index], msg.param_index, len(names))
            return
        if name not in self.params:
            return  # unknown parameters get no answer, as on the real autopilots
        if kind == "PARAM_SET":
            value = float(msg.param_value)
            if not math.isfinite(value):
                return
            self.params[name] = value
            self._apply_params()
        self._send_param(link, name, names.index(name), len(names))

    def _send_param(self, link: Link, name: str, index: int, count: int) -> None:
        link.conn.mav.param_value_send(name.encode(), float(self.params[name]), M.MAV_PARAM_TYPE_REAL32, count, index)

    # -- outgoing ----------------------------------------------------------------------------
    def _send_heartbeat(self, link: Link) -> None:
        ap = self.autopilot
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_ACTIVE if ap.armed else (M.MAV_STATE_STANDBY if ap.ready(self.now) else M.MAV_STATE_BOOT)
        link.conn.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, ap.autopilot, base, ap.custom_mode, status)

    def _send_sys_status(self, link: Link) -> None:
        ap = self.autopilot
        gps_ok = ap.gps_ok(self.now) if isinstance(ap, ArduCopter) else ap.ready(self.now)
        health = SENSORS if gps_ok else SENSORS & ~M.MAV_SYS_STATUS_SENSOR_GPS
        prearm = ap.prearm_ok(self.now) if isinstance(ap, ArduCopter) else ap.ready(self.now)
        if prearm:
            health |= M.MAV_SYS_STATUS_PREARM_CHECK
        present = SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK
        remaining, volts = self._battery()
        link.conn.mav.sys_status_send(present, present, health, 250, int(volts * 1000), 1000 if ap.armed else 50,
                                      int(remaining), 0, 0, 0, 0, 0, 0)

    def _drain_battery(self, dt: float) -> None:
        """PX4 SITL's battery simulator: while armed the charge falls by 100% per SIM_BAT_DRAIN
        seconds, down to SIM_BAT_MIN_PCT, never below; raising SIM_BAT_MIN_PCT in flight raises the
        charge with it (a battery estimate that recovers). Lowering both is how a low battery is
        injected (`statrack faults`' low_battery row)."""
        drain_s = max(self.params["SIM_BAT_DRAIN"], 1e-3)
        floor = min(max(self.params["SIM_BAT_MIN_PCT"], 0.0), 100.0)
        if self.autopilot.armed:
            self.battery_pct -= 100.0 * dt / drain_s
        self.battery_pct = min(max(self.battery_pct, floor), 100.0)

    def _battery(self) -> tuple[float, float]:
        remaining = self.battery_pct
        return remaining, 14.8 + 2.0 * remaining / 100.0

    def _send_system_time(self, link: Link) -> None:
        if link.lockstep_allowed_ms is not None:
            return  # on a lockstep link SYSTEM_TIME is the step's marker, sent by _lockstep_answer
        link.conn.mav.system_time_send(self._unix_usec(), self.time_boot_ms)

    def _send_gps(self, link: Link) -> None:
        lat, lon, alt = self.global_position()
        v = self.vehicle.state.velocity_ned
        fix = 3 if (self.now >= 0.25 * self.autopilot.boot_time_s) else 1
        cog = int((math.degrees(math.atan2(v[1], v[0])) % 360) * 100)
        link.conn.mav.gps_raw_int_send(int(self.now * 1e6), fix, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                       80, 120, int(np.hypot(v[0], v[1]) * 100), cog, 12)

    def _send_attitude(self, link: Link) -> None:
        s = self.vehicle.state
        link.conn.mav.attitude_send(self.time_boot_ms, s.roll, s.pitch, s.yaw, s.roll_rate, s.pitch_rate, s.yaw_rate)

    def _send_attitude_quaternion(self, link: Link) -> None:
        s = self.vehicle.state
        q = quaternion_from_euler(s.roll, s.pitch, s.yaw)
        link.conn.mav.attitude_quaternion_send(self.time_boot_ms, *q, s.roll_rate, s.pitch_rate, s.yaw_rate)

    def _send_gimbal_status(self, link: Link) -> None:
        s = self.vehicle.state
        self.gimbal.send_device_attitude_status(link.conn.mav, self.time_boot_ms, s.yaw, s.yaw_rate)

    def _send_mount_status(self, link: Link) -> None:
        self.gimbal.send_mount_status(link.conn.mav, self.vehicle.state.yaw)

    def _send_local_position(self, link: Link) -> None:
        s = self.vehicle.state
        link.conn.mav.local_position_ned_send(self.time_boot_ms, *(float(v) for v in s.position_ned),
                                              *(float(v) for v in s.velocity_ned))

    def _send_global_position(self, link: Link) -> None:
        s = self.vehicle.state
        lat, lon, alt = self.global_position()
        v = s.velocity_ned * 100
        heading = int((math.degrees(s.yaw) % 360) * 100)
        link.conn.mav.global_position_int_send(self.time_boot_ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                               int(s.altitude_m * 1000), int(v[0]), int(v[1]), int(v[2]), heading)

    def _send_home(self, link: Link) -> None:
        lat, lon, alt = self.home
        link.conn.mav.home_position_send(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0.0, 0.0, 0.0,
                                         [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)

    def _send_ext_state(self, link: Link) -> None:
        ap, s = self.autopilot, self.vehicle.state
        if not ap.armed or (s.on_ground and ap.behaviour != Behaviour.TAKEOFF):
            landed = M.MAV_LANDED_STATE_ON_GROUND
        elif ap.behaviour == Behaviour.TAKEOFF:
            landed = M.MAV_LANDED_STATE_TAKEOFF
        elif ap.behaviour == Behaviour.LAND:
            landed = M.MAV_LANDED_STATE_LANDING
        else:
            landed = M.MAV_LANDED_STATE_IN_AIR
        link.conn.mav.extended_sys_state_send(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def _send_battery(self, link: Link) -> None:
        remaining, volts = self._battery()
        cells = [int(volts * 1000 / 4)] * 4 + [65535] * 6
        link.conn.mav.battery_status_send(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2500, cells,
                                          1000 if self.autopilot.armed else 50, -1, -1, int(remaining))

    def _send_rc_channels(self, link: Link) -> None:
        ap = self.autopilot
        throttle = ap.throttle_us(self.now) if isinstance(ap, ArduCopter) else 1000
        channels = [1500, 1500, throttle, 1500] + [1000] * 14
        link.conn.mav.rc_channels_send(self.time_boot_ms, 18, *channels, 255)

    def _send_vfr_hud(self, link: Link) -> None:
        s = self.vehicle.state
        speed = float(np.hypot(*s.velocity_ned[:2]))
        link.conn.mav.vfr_hud_send(speed, speed, int(math.degrees(s.yaw) % 360), 50 if self.autopilot.armed else 0,
                                   self.global_position()[2], -float(s.velocity_ned[2]))

    def _send_autopilot_version(self, link: Link) -> None:
        caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
        version = (1 << 24) | (15 << 16) | 255 if self.cfg.autopilot == "px4" else (4 << 24) | (5 << 16) | 255
        link.conn.mav.autopilot_version_send(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                             0x5354415452414B00 + self.cfg.seed)


def _json_float(value: float) -> float | str:
    """A float as JSON can hold it: NaN and infinities as strings (what arrived must be kept)."""
    value = float(value)
    return value if math.isfinite(value) else repr(value)


def main(config: SimConfig, ready_file: str | None = None) -> int:
    """Run the simulator until SIGTERM/SIGINT. `ready_file`: written once every link is open
    (servers listening), so a parent process can wait for that instead of sleeping."""
    sim = VehicleSimulator(config)
    if ready_file:
        Path(ready_file).write_text(f"{os.getpid()}\n")
    signal.signal(signal.SIGTERM, sim.stop)
    signal.signal(signal.SIGINT, sim.stop)
    sim.run()
    return 0
