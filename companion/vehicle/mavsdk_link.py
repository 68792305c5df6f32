"""`VehicleLink` over MAVSDK (the native `mavsdk` 4.x package): PX4 Offboard and ArduPilot GUIDED
through the Offboard plugin, with these facts of MAVSDK (its Offboard plugin's source, and
MAVSDK 4.1 against ArduCopter SITL):

- MAVSDK re-sends the last setpoint at 20 Hz by itself; the companion therefore sends a fresh
  setpoint every cycle (zero when the safety governor says so), so what MAVSDK repeats is never
  older than one cycle.
- MAVSDK does not ask ArduPilot for telemetry; `set_rate_*` does, and is called on connect.
- Velocity goes as `VelocityBodyYawspeed` (the only type with a yaw *rate*): NED velocities are
  rotated into the heading frame with the newest yaw.
- Link loss is detected from the attitude stream's own timestamps, not MAVSDK's 3 s timeout.
- No gimbal: MAVSDK's Gimbal plugin gives a gimbal's attitude (`subscribe_attitude`) only once a
  gimbal manager has answered with GIMBAL_MANAGER_INFORMATION, and stamps it with the gimbal
  device's own time_boot_ms, which MAVSDK offers no way to place on the companion's clock (nor
  does this link for the vehicle's attitude, which it stamps when polled). `gimbal_at` is
  therefore always None and the geometry uses the camera model's fixed mount; the pymavlink link
  reads the gimbal.
- MAVSDK's `is_armable` on ArduPilot is the SYS_STATUS pre-arm bit of the *current* mode, which in
  STABILIZE (the mode ArduPilot boots in, and forces again when its boot ends) is set before the
  GPS/EKF checks pass, so it says "ready" while arming is still refused. The link therefore puts
  ArduPilot in GUIDED itself (through `mavlink_direct`: MAVSDK has no call for an ArduPilot mode),
  waits for the bit in GUIDED, and arms with GUIDED set just before each attempt, retrying
  refusals and logging the "PreArm: ..." reason from the status texts.
"""

from __future__ import annotations

import collections
import json
import logging
import math
import threading

import numpy as np

from ..clock import LockstepClock, LockstepError, MonotonicClock
from .base import (LinkError, PoseHistory, VehicleState, arm_when_ready, battery_percent, state_at,
                   wait_for_altitude)
from .urls import parse_mavlink_url

log = logging.getLogger(__name__)

MODE_LAG_S = 1.5  # how old MAVSDK's flight mode may be: one 1 Hz heartbeat period, and a margin

AP_GUIDED = 4  # ArduCopter mode number
MAV_RESULT_ACCEPTED = 0


class MavsdkLink:
    name = "mavsdk"

    def __init__(self, url: str, autopilot: str, poll_hz: float = 50.0,
                 clock: MonotonicClock | LockstepClock | None = None) -> None:
        try:
            from mavsdk import ComponentType, Configuration, Mavsdk
        except ImportError as exc:  # the package is a declared dependency; say so if it is broken
            raise LinkError(f"the mavsdk package cannot be imported: {exc}") from None
        if autopilot not in ("px4", "ardupilot"):
            raise LinkError(f"autopilot must be px4 or ardupilot, got {autopilot!r}")
        self.url, self.autopilot = parse_mavlink_url(url).mavsdk, autopilot  # either spelling
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        result = self._mavsdk.add_any_connection(self.url)
        if int(result) != 0:
            raise LinkError(f"MAVSDK cannot open {self.url}: {result!r}")
        self.poll_period = 1.0 / poll_hz
        self.state = VehicleState()
        self.history = PoseHistory()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_attitude_stamp = None
        self._gimbal_noted = False
        self.sent_setpoints = 0
        self.direct = None  # MAVSDK's mavlink_direct plugin (ArduPilot only)
        self._texts: collections.deque = collections.deque(maxlen=32)  # (serial, text)
        self._text_serial = 0
        self._last_refusal: str | None = None
        # MAVSDK's own threads run on the wall clock: with a lockstep clock the link waits in
        # simulated time and allows each step on its own connection (mavsdk_lockstep.py), after
        # the setpoints it handed MAVSDK; telemetry still arrives when MAVSDK passes it on, so a
        # lockstep flight over MAVSDK is close to, not bit-identical with, its rerun
        self.clock = clock or MonotonicClock()

    def connect(self, timeout: float = 30.0) -> VehicleState:
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.offboard import Offboard
        from mavsdk.plugins.telemetry import Telemetry

        if self._thread is not None:  # connected already (the pre-flight checks connect first)
            return self.snapshot()
        system = self._mavsdk.first_autopilot(timeout)
        if system is None:
            raise LinkError(f"MAVSDK found no autopilot on {self.url} within {timeout:.0f} s")
        self.telemetry, self.action, self.offboard = Telemetry(system), Action(system), Offboard(system)
        if self.clock.simulated:  # the simulator must not run past setpoints still on their way
            from .mavsdk_lockstep import MavsdkLockstepEndpoint

            self.clock.add_endpoint(MavsdkLockstepEndpoint(system))
        for setter, hz in (("set_rate_position_velocity_ned", 20.0), ("set_rate_attitude_euler", 20.0),
                           ("set_rate_position", 5.0), ("set_rate_in_air", 2.0), ("set_rate_landed_state", 2.0)):
            try:
                getattr(self.telemetry, setter)(hz)
            except Exception as exc:  # PX4 streams anyway; ArduPilot needs the request
                log.warning("MAVSDK %s(%s) failed: %s", setter, hz, exc)
        if self.autopilot == "ardupilot":
            self._request_ardupilot_status(system)
        try:
            self._text_handle = self.telemetry.subscribe_status_text(self._on_status_text)
        except Exception as exc:  # only the reasons of refusals are lost without it
            log.warning("MAVSDK status text subscription failed: %s", exc)
        # in lockstep the poller takes part in simulated time: on the wall clock its 50 Hz would be a
        # few Hz of a simulation that runs ten times faster, and the follow would steer on old positions
        self._thread = self.clock.start_thread(self._poll, "mavsdk-telemetry")
        end = self.clock.now() + timeout
        while self.clock.now() < end:
            if self.snapshot().last_heartbeat is not None:
                return self.snapshot()
            self.clock.sleep(0.05)
        raise LinkError("MAVSDK connected but no attitude telemetry arrived")

    def _request_ardupilot_status(self, system) -> None:
        """MAVSDK does not ask ArduPilot for SYS_STATUS (its health source): ask through mavlink_direct."""
        import json

        from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage

        self.direct = MavlinkDirect(system)
        for msg_id, interval_us in ((1, 500000), (245, 500000)):  # SYS_STATUS, EXTENDED_SYS_STATE
            fields = {"target_system": 1, "target_component": 1, "command": 511, "confirmation": 0,
                      "param1": msg_id, "param2": interval_us, "param3": 0, "param4": 0, "param5": 0, "param6": 0,
                      "param7": 0}
            try:
                ack = self.direct.send_command(MavlinkMessage(message_name="COMMAND_LONG", target_system_id=1,
                                                              target_component_id=1, fields_json=json.dumps(fields)))
                log.debug("SET_MESSAGE_INTERVAL(%d) answered %s", msg_id, ack.fields_json)
            except Exception as exc:  # without it, readiness falls back to retrying arm and takeoff
                log.warning("could not request message %d from ArduPilot: %s", msg_id, exc)

    def _on_status_text(self, status, _user_data=None) -> None:
        """The autopilot's own words, kept so that a refused arming can be explained."""
        with self._lock:
            self._text_serial += 1
            self._texts.append((self._text_serial, str(status.text)))
        log.debug("autopilot says: %s", status.text)

    def _text_mark(self) -> int:
        with self._lock:
            return self._text_serial

    def _refusal_since(self, mark: int) -> str | None:
        with self._lock:
            texts = [t for serial, t in self._texts if serial > mark and t.startswith(("PreArm", "Arm"))]
        return texts[-1] if texts else None

    def _set_ardupilot_mode(self, mode: int) -> int:
        """MAV_CMD_DO_SET_MODE through mavlink_direct; the autopilot's MAV_RESULT."""
        if self.direct is None:
            raise LinkError("cannot set an ArduPilot mode: MAVSDK's mavlink_direct plugin is not available")
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        fields = {"target_system": 1, "target_component": 1, "command": 176, "confirmation": 0, "param1": 1,
                  "param2": mode, "param3": 0, "param4": 0, "param5": 0, "param6": 0, "param7": 0}
        try:
            ack = self.direct.send_command(MavlinkMessage(message_name="COMMAND_LONG", target_system_id=1,
                                                          target_component_id=1, fields_json=json.dumps(fields)))
            return int(json.loads(ack.fields_json)["result"])
        except Exception as exc:  # no answer, or an answer without a result
            raise LinkError(f"setting ArduPilot mode {mode} failed: {exc}") from None

    def _poll(self) -> None:
        from mavsdk.plugins.telemetry import FlightMode

        while not self._stop.is_set():
            try:
                pv = self.telemetry.position_velocity_ned()
                att = self.telemetry.attitude_euler()
                mode = self.telemetry.flight_mode()
                armed = self.telemetry.armed()
                health = self.telemetry.health()
                in_air = self.telemetry.in_air()
                battery = self._battery_percent()
            except Exception as exc:  # a broken link must not kill the poller
                log.debug("MAVSDK telemetry poll failed: %s", exc)
                if not self._wait_poll_period():
                    return
                continue
            now = self.clock.now()
            with self._lock:
                st = self.state
                st.position_ned = np.array([pv.position.north_m, pv.position.east_m, pv.position.down_m])
                st.velocity_ned = np.array([pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s])
                st.position_time = now
                st.roll, st.pitch, st.yaw = (math.radians(att.roll_deg), math.radians(att.pitch_deg),
                                             math.radians(att.yaw_deg))
                stamp = getattr(att, "timestamp_us", None)
                if stamp != self._last_attitude_stamp:  # the autopilot is still talking
                    self._last_attitude_stamp = stamp
                    st.last_heartbeat = now
                    st.attitude_time = now
                st.mode = FlightMode(int(mode)).name if int(mode) in FlightMode._value2member_map_ else str(mode)
                st.custom_mode = int(mode)
                st.armed = bool(armed)
                st.landed = not bool(in_air)
                st.prearm_ok = bool(health.is_armable and health.is_local_position_ok)
                st.battery_pct = battery
                self.history.add(now, st.roll, st.pitch, st.yaw, st.position_ned)
            if not self._wait_poll_period():
                return

    def _wait_poll_period(self) -> bool:
        """Wait one poll period on the link's clock; False when the simulator's lockstep has ended."""
        try:
            self.clock.sleep(self.poll_period)
        except LockstepError:
            return False
        return True

    def _battery_percent(self) -> float | None:
        """MAVSDK's remaining charge (0-100 in MAVSDK 2 and later), None where there is none."""
        try:
            return battery_percent(self.telemetry.battery().remaining_percent)
        except Exception as exc:  # no battery telemetry: the low-battery rule then has nothing to go by
            log.debug("MAVSDK battery poll failed: %s", exc)
            return None

    def snapshot(self) -> VehicleState:
        with self._lock:
            return self.state.copy()

    def state_at(self, t: float) -> VehicleState:
        return state_at(self.snapshot(), self.history, t)

    def gimbal_at(self, t: float) -> None:
        """Always None: this link does not read a gimbal (see the module's notes), so the geometry
        uses the fixed mount; said once."""
        if not self._gimbal_noted:
            self._gimbal_noted = True
            log.info("the MAVSDK link does not read a gimbal's attitude: camera geometry uses the fixed mount "
                     "(--link pymavlink reads GIMBAL_DEVICE_ATTITUDE_STATUS and MOUNT_STATUS)")
        return None

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:  # MAVSDK raises ActionError / OffboardError with the autopilot's answer
            raise LinkError(f"{what} failed: {exc}") from None

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Until the autopilot reports itself ready for a position-controlled flight: on
        ArduPilot in GUIDED, set again whenever another mode shows (see the module's notes); a
        refused arming is still retried by `arm_and_takeoff`."""
        from mavsdk.plugins.telemetry import FlightMode

        end = self.clock.now() + timeout
        next_mode_request = -math.inf
        while self.clock.now() < end:
            st = self.snapshot()
            if self.autopilot == "ardupilot" and st.custom_mode != int(FlightMode.OFFBOARD):  # GUIDED shows so
                if self.clock.now() >= next_mode_request:
                    next_mode_request = self.clock.now() + 1.0
                    try:
                        self._set_ardupilot_mode(AP_GUIDED)
                    except LinkError as exc:  # unanswered: asked again in a second
                        log.debug("%s", exc)
            elif st.prearm_ok:
                return
            self.clock.sleep(0.2)
        raise LinkError(f"autopilot not ready to arm within {timeout:.0f} s")

    def _retry(self, what: str, fn, timeout: float) -> None:
        end = self.clock.now() + timeout
        error: LinkError | None = None
        while self.clock.now() < end:
            try:
                self._call(what, fn)
                return
            except LinkError as exc:  # e.g. a takeoff sent before the autopilot has settled
                error = exc
                self.clock.sleep(0.5)
        raise error or LinkError(f"{what} timed out")

    def _try_arm(self) -> str | None:
        """One arming attempt (ArduPilot: in GUIDED, set just before); None once armed, else the
        error MAVSDK reported, with the autopilot's stated reason kept for the log."""
        if self.autopilot == "ardupilot":
            try:
                result = self._set_ardupilot_mode(AP_GUIDED)
            except LinkError as exc:
                return str(exc)
            if result != MAV_RESULT_ACCEPTED:  # e.g. an ArduPilot that wants a position first
                return f"GUIDED refused (MAV_RESULT {result})"
        mark = self._text_mark()
        try:
            self._call("arm", self.action.arm)
            return None
        except LinkError as exc:
            # the reason is sent just before the answer, but MAVSDK may hand it over a little later
            self.clock.sleep(0.1)
            self._last_refusal = self._refusal_since(mark)
            return str(exc)

    def arm_and_takeoff(self, altitude_m: float, timeout: float = 60.0, arm_timeout: float = 30.0) -> None:
        """Arm (retrying refusals for up to `arm_timeout`), take off, and wait for the altitude.
        MAVSDK's takeoff on ArduPilot sets GUIDED and then sends MAV_CMD_NAV_TAKEOFF, which
        also covers an arming that the end of ArduPilot's boot put in STABILIZE."""
        self._call("set_takeoff_altitude", self.action.set_takeoff_altitude, float(altitude_m))
        self._last_refusal = None
        arm_when_ready(self, self._try_arm, lambda: self._last_refusal, arm_timeout)
        self._retry("takeoff", self.action.takeoff, 10.0)  # armed on the ground: auto-disarm after 10 s
        # MAVSDK's flight mode is its last heartbeat's, and when that arrived is not told: the mode
        # from before the takeoff (ArduPilot's STABILIZE) may show for up to a heartbeat period more
        wait_for_altitude(self, altitude_m, timeout, since=self.clock.now() + MODE_LAG_S)

    def start_follow(self) -> None:
        self.send_velocity(0.0, 0.0, 0.0, 0.0)  # MAVSDK needs a setpoint before start()
        self._call("offboard start", self.offboard.start)
        end = self.clock.now() + 5.0
        while self.clock.now() < end:
            if self.follow_mode_active():
                return
            # keep the stream alive ourselves until the mode shows: MAVSDK's own re-sends run on the
            # wall clock, and a simulator in lockstep can pass COM_OF_LOSS_T between two of them
            self.send_velocity(0.0, 0.0, 0.0, 0.0)
            self.clock.sleep(0.05)
        raise LinkError("offboard started but the flight mode never showed it")

    def follow_mode_active(self, state: VehicleState | None = None) -> bool:
        from mavsdk.plugins.telemetry import FlightMode

        st = state or self.snapshot()
        return st.custom_mode == int(FlightMode.OFFBOARD)  # MAVSDK reports ArduPilot GUIDED as OFFBOARD too

    def companion_mode_active(self, state: VehicleState | None = None) -> bool:
        """A mode the companion itself puts the vehicle in (takeoff, hold, offboard; ArduPilot's
        GUIDED shows as OFFBOARD): any other is the operator's or a failsafe's."""
        from mavsdk.plugins.telemetry import FlightMode

        st = state or self.snapshot()
        ours = {FlightMode.TAKEOFF, FlightMode.HOLD, FlightMode.OFFBOARD}
        return st.custom_mode in {int(m) for m in ours}

    def send_velocity(self, north: float, east: float, down: float, yaw_rate: float) -> None:
        from mavsdk.plugins.offboard import VelocityBodyYawspeed

        values = (north, east, down, yaw_rate)
        if not all(math.isfinite(v) for v in values):
            raise LinkError(f"refusing a non-finite setpoint {values}")
        yaw = self.snapshot().yaw
        c, s = math.cos(yaw), math.sin(yaw)
        body = VelocityBodyYawspeed(c * north + s * east, -s * north + c * east, down, math.degrees(yaw_rate))
        self._call("set_velocity_body", self.offboard.set_velocity_body, body)
        self.sent_setpoints += 1

    def hold(self) -> int:
        """MAVSDK's Hold: PX4 Hold; on ArduPilot MAVSDK sends BRAKE, which holds position and
        altitude (LOITER would follow the resting throttle stick down)."""
        self._call("hold", self.action.hold)
        return 0

    def return_home(self) -> int:
        self._call("return_to_launch", self.action.return_to_launch)
        return 0

    def land(self) -> int:
        self._call("land", self.action.land)
        return 0

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            self._mavsdk.destroy()
        except Exception as exc:  # already torn down
            log.debug("MAVSDK destroy: %s", exc)
