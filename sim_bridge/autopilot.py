"""Flight-mode logic of the embedded autopilot, with a PX4 and an ArduPilot Copter personality.

Both personalities share the same behaviours (hold, takeoff, external velocity/position
setpoints, return, land) and differ where the real autopilots differ (per the PX4 Offboard and
ArduPilot Copter GUIDED docs, and as PX4 SIH and ArduCopter SITL were seen to behave): mode
numbers and heartbeat, when arming is allowed, how OFFBOARD/GUIDED is entered and
left, which SET_POSITION_TARGET_LOCAL_NED frames and masks are accepted, and the setpoint
timeouts (PX4 COM_OF_LOSS_T = 1 s to Hold; ArduPilot GUID_TIMEOUT = 3 s to a stop).

ArduPilot also keeps a pilot's throttle: its pilot-controlled modes (LOITER, ALT_HOLD, POSHOLD)
climb or sink with RC3, and SITL's RC3 rests at 1000 us (stick down), so such a mode sinks and
lands unless a pilot or an RC override holds the stick at mid. A companion that wants the
vehicle to stay where it is uses BRAKE (or GUIDED), not LOITER.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from .boot_times import BOOT_TIME_S
from .physics import Command, Multicopter

# SET_POSITION_TARGET_LOCAL_NED type masks (1 = ignore).
IGNORE_POSITION = 0b111
IGNORE_VELOCITY = 0b111 << 3
IGNORE_ACCEL = 0b111 << 6
FORCE = 1 << 9
IGNORE_YAW = 1 << 10
IGNORE_YAW_RATE = 1 << 11


@dataclass
class Setpoint:
    time: float
    frame: int
    position: np.ndarray | None
    velocity: np.ndarray | None
    yaw: float | None
    yaw_rate: float | None
    origin_ned: np.ndarray  # vehicle position when received (offset frames)
    origin_yaw: float


def decode_setpoint(msg, now: float, sim: Multicopter) -> Setpoint | None:
    """The position/velocity/yaw parts that a type mask selects; None for unsupported combinations."""
    mask = int(msg.type_mask)
    use_pos = not mask & IGNORE_POSITION
    use_vel = not mask & IGNORE_VELOCITY
    use_acc = not mask & IGNORE_ACCEL
    if use_acc or not (use_pos or use_vel):
        return None  # acceleration setpoints are not simulated
    values = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yaw, msg.yaw_rate]
    if not all(math.isfinite(float(v)) for v in values[:6] if v is not None):
        return None
    yaw = None if mask & IGNORE_YAW else float(msg.yaw)
    yaw_rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)
    if yaw is not None and not math.isfinite(yaw):
        yaw = None
    if yaw_rate is not None and not math.isfinite(yaw_rate):
        yaw_rate = None
    return Setpoint(now, int(msg.coordinate_frame),
                    np.array([msg.x, msg.y, msg.z], float) if use_pos else None,
                    np.array([msg.vx, msg.vy, msg.vz], float) if use_vel else None,
                    yaw, yaw_rate, sim.state.position_ned.copy(), sim.state.yaw)


class Behaviour:
    """What the vehicle does this step, independent of the autopilot's naming."""

    IDLE, HOLD, TAKEOFF, EXTERNAL, RETURN, LAND = "idle", "hold", "takeoff", "external", "return", "land"
    PILOT = "pilot"  # position held, climb rate from the pilot's throttle (ArduPilot LOITER and the like)


class Personality:
    """Shared state and behaviours; subclasses define the autopilot-specific rules."""

    autopilot: int
    name: str
    boot_time_s: float
    velocity_timeout_s: float
    accepted_frames: tuple[int, ...]

    def __init__(self, sim: Multicopter, boot_time_s: float | None = None) -> None:
        self.sim = sim
        if boot_time_s is not None:
            self.boot_time_s = boot_time_s
        self.armed = False
        self.armed_at = 0.0
        self.landed_since: float | None = 0.0
        self.behaviour = Behaviour.IDLE
        self.hold_position = sim.state.position_ned.copy()
        self.hold_yaw = sim.state.yaw
        self.takeoff_altitude = 2.5
        self.setpoint: Setpoint | None = None
        self.last_setpoint_time = -math.inf
        self.rtl_altitude = 15.0
        self.land_speed = 0.7
        self.events: list[str] = []  # human-readable log of mode changes, for the console

    # -- helpers -----------------------------------------------------------------------------
    def ready(self, now: float) -> bool:
        return now >= self.boot_time_s

    def _hold_here(self) -> None:
        self.hold_position = self.sim.state.position_ned.copy()
        self.hold_yaw = self.sim.state.yaw

    def _hold_command(self) -> Command:
        error = self.hold_position - self.sim.state.position_ned
        return Command(velocity_ned=self.sim.limits.position_gain * error, yaw=self.hold_yaw)

    def _external_command(self, now: float) -> Command:
        sp = self.setpoint
        if sp is None:
            return self._hold_command()
        body = sp.frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED)
        velocity = np.zeros(3)
        if sp.velocity is not None:
            velocity = self.sim.body_to_ned(sp.velocity) if body else sp.velocity.copy()
        if sp.position is not None:
            if sp.frame == mav.MAV_FRAME_LOCAL_NED:
                target = sp.position
            elif sp.frame == mav.MAV_FRAME_LOCAL_OFFSET_NED:
                target = sp.origin_ned + sp.position
            else:  # body frames: offsets from where the vehicle was, along its heading then
                c, s = math.cos(sp.origin_yaw), math.sin(sp.origin_yaw)
                f, r, d = sp.position
                target = sp.origin_ned + np.array([c * f - s * r, s * f + c * r, d])
            velocity = velocity + self.sim.limits.position_gain * (target - self.sim.state.position_ned)
        yaw = sp.yaw
        if yaw is not None and body:
            yaw = sp.origin_yaw + yaw
        if sp.yaw_rate is None and yaw is None:
            return Command(velocity_ned=velocity, yaw_rate=0.0)
        return Command(velocity_ned=velocity, yaw_rate=sp.yaw_rate, yaw=yaw)

    def _return_command(self) -> tuple[Command, bool]:
        """Climb to the return altitude, fly home, then report arrival."""
        st = self.sim.state
        if st.altitude_m < self.rtl_altitude - 0.5 and np.hypot(*st.position_ned[:2]) > 2.0:
            return Command(velocity_ned=np.array([0.0, 0.0, -self.sim.limits.max_climb_speed]), yaw=st.yaw), False
        error = -st.position_ned[:2]
        distance = float(np.hypot(*error))
        if distance < 1.0:
            return Command(velocity_ned=np.zeros(3), yaw=st.yaw), True
        velocity = np.zeros(3)
        velocity[:2] = error / distance * min(5.0, distance)
        velocity[2] = 1.0 * (-self.rtl_altitude - st.position_ned[2])
        return Command(velocity_ned=velocity, yaw=math.atan2(error[1], error[0])), False

    def _land_command(self) -> Command:
        error = self.hold_position[:2] - self.sim.state.position_ned[:2]
        return Command(velocity_ned=np.array([error[0], error[1], self.land_speed]), yaw=self.hold_yaw)

    def _behave(self, kind: str) -> None:
        """Enter the behaviour a mode asks for; disarmed on the ground it stays idle."""
        if kind in (Behaviour.HOLD, Behaviour.LAND, Behaviour.PILOT):
            self._hold_here()
        self.behaviour = kind if self.armed else Behaviour.IDLE

    def arm(self, now: float) -> None:
        self.armed, self.armed_at, self.landed_since = True, now, now
        self._hold_here()
        self.events.append("armed")

    def disarm(self, reason: str) -> None:
        if self.armed:
            self.events.append(f"disarmed ({reason})")
        self.armed = False
        self.behaviour = Behaviour.IDLE

    def accept_setpoint(self, sp: Setpoint) -> bool:
        return sp.frame in self.accepted_frames

    # -- per-step ----------------------------------------------------------------------------
    def command(self, now: float) -> Command:
        st = self.sim.state
        b = self.behaviour
        if not self.armed or b == Behaviour.IDLE:
            return Command()
        if b == Behaviour.TAKEOFF:
            if st.altitude_m >= self.takeoff_altitude - 0.1:
                self.on_takeoff_complete(now)
                return self._hold_command()
            error = self.hold_position[:2] - st.position_ned[:2]
            climb = min(1.5, 0.5 + 1.0 * (self.takeoff_altitude - st.altitude_m))
            return Command(velocity_ned=np.array([error[0], error[1], -climb]), yaw=self.hold_yaw)
        if b == Behaviour.EXTERNAL:
            return self._external_command(now)
        if b == Behaviour.RETURN:
            cmd, home = self._return_command()
            if home:
                self._hold_here()
                self.behaviour = Behaviour.LAND
            return cmd
        if b == Behaviour.LAND:
            return self._land_command()
        return self._hold_command()

    def after_step(self, now: float) -> None:
        """Landing detection and auto-disarm, common to both autopilots."""
        st = self.sim.state
        if not self.armed:
            return
        if st.on_ground and abs(st.velocity_ned[2]) < 0.1:
            if self.landed_since is None:
                self.landed_since = now
            if self.behaviour in (Behaviour.LAND, Behaviour.RETURN) and now - self.landed_since > 2.0:
                self.disarm("landed")
            elif self.behaviour != Behaviour.TAKEOFF and now - self.landed_since > self.disarm_delay_s:
                self.disarm("auto-disarm on the ground")
        else:
            self.landed_since = None

    disarm_delay_s = 10.0

    def on_takeoff_complete(self, now: float) -> None:
        self._hold_here()
        self.behaviour = Behaviour.HOLD


# --------------------------------------------------------------------------------------------
class PX4(Personality):
    """PX4 multicopter: custom_mode = main << 16 | sub << 24; OFFBOARD needs a live setpoint stream."""

    name = "px4"
    autopilot = mav.MAV_AUTOPILOT_PX4
    boot_time_s = BOOT_TIME_S[name]
    accepted_frames = (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_NED)
    MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED = 1, 2, 3, 4, 5, 6, 7
    READY, TAKEOFF, LOITER, MISSION, RTL, LAND = 1, 2, 3, 4, 5, 6
    offboard_loss_s = 1.0  # COM_OF_LOSS_T
    disarm_delay_s = 10.0  # COM_DISARM_PRFLT

    def __init__(self, sim: Multicopter, boot_time_s: float | None = None) -> None:
        super().__init__(sim, boot_time_s)
        self.main, self.sub = self.AUTO, self.LOITER
        self.velocity_timeout_s = self.offboard_loss_s
        self.rtl_altitude = 30.0

    @property
    def custom_mode(self) -> int:
        return (self.main << 16) | (self.sub << 24 if self.main == self.AUTO else 0)

    @property
    def mode_name(self) -> str:
        if self.main == self.AUTO:
            return {1: "AUTO.READY", 2: "AUTO.TAKEOFF", 3: "AUTO.LOITER", 4: "AUTO.MISSION", 5: "AUTO.RTL",
                    6: "AUTO.LAND"}.get(self.sub, f"AUTO.{self.sub}")
        return {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}.get(self.main, "?")

    def _enter(self, main: int, sub: int, now: float) -> int:
        if main == self.OFFBOARD and now - self.last_setpoint_time > 0.5:
            return mav.MAV_RESULT_TEMPORARILY_REJECTED  # "no offboard signal": stream setpoints first
        if main == self.AUTO and sub == self.TAKEOFF:
            return self.takeoff(math.nan, now)
        if main not in (1, 2, 3, 4, 5, 6, 7) or (main == self.AUTO and sub not in (1, 2, 3, 4, 5, 6)):
            return mav.MAV_RESULT_DENIED
        self.main, self.sub = main, sub if main == self.AUTO else 0
        if main == self.OFFBOARD:
            self._behave(Behaviour.EXTERNAL)
        elif main == self.AUTO and sub == self.RTL:
            self._behave(Behaviour.RETURN)
        elif main == self.AUTO and sub == self.LAND:
            self._behave(Behaviour.LAND)
        else:
            self._behave(Behaviour.HOLD)
        self.events.append(f"mode {self.mode_name}")
        return mav.MAV_RESULT_ACCEPTED

    def set_mode(self, base_mode: int, custom_main: int, custom_sub: int, now: float) -> int:
        if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mav.MAV_RESULT_UNSUPPORTED
        return self._enter(int(custom_main), int(custom_sub), now)

    def set_mode_from_custom(self, custom_mode: int, now: float) -> int:
        return self._enter((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF, now)

    def arm_request(self, now: float) -> int:
        if not self.ready(now):
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        if self.main == self.OFFBOARD and now - self.last_setpoint_time > self.offboard_loss_s:
            return mav.MAV_RESULT_DENIED
        self.arm(now)
        if self.main == self.OFFBOARD:
            self.behaviour = Behaviour.EXTERNAL
        elif self.main == self.AUTO and self.sub in (self.READY, self.LOITER):
            self.behaviour = Behaviour.HOLD
        else:
            self.behaviour = Behaviour.HOLD
        return mav.MAV_RESULT_ACCEPTED

    def takeoff(self, altitude_amsl: float, now: float, home_alt: float = 0.0, default_alt: float = 2.5) -> int:
        if not self.armed:
            return mav.MAV_RESULT_DENIED
        target = altitude_amsl - home_alt if math.isfinite(altitude_amsl) else default_alt
        self.takeoff_altitude = max(float(target), 1.0)
        self._hold_here()
        self.main, self.sub = self.AUTO, self.TAKEOFF
        self.behaviour = Behaviour.TAKEOFF
        self.events.append(f"takeoff to {self.takeoff_altitude:.1f} m")
        return mav.MAV_RESULT_ACCEPTED

    def on_takeoff_complete(self, now: float) -> None:
        super().on_takeoff_complete(now)
        self.main, self.sub = self.AUTO, self.LOITER

    def on_setpoint(self, sp: Setpoint, now: float) -> None:
        self.setpoint, self.last_setpoint_time = sp, now  # kept as proof of life even outside OFFBOARD

    def watchdog(self, now: float) -> None:
        if self.main == self.OFFBOARD and now - self.last_setpoint_time > self.offboard_loss_s:
            self.events.append("offboard setpoints lost: failsafe to Hold")
            self.setpoint = None
            self._enter(self.AUTO, self.LOITER, now)

    def disarm(self, reason: str) -> None:
        super().disarm(reason)
        if self.main == self.AUTO and self.sub in (self.LAND, self.RTL, self.TAKEOFF):
            self.main, self.sub = self.AUTO, self.LOITER


# --------------------------------------------------------------------------------------------
class ArduCopter(Personality):
    """ArduPilot Copter: custom_mode is the Copter mode number; GUIDED takes setpoints.

    Readiness as ArduCopter SITL shows it: the pre-arm checks wait for GPS and the EKF (about
    40 s of simulated time there; `boot_time_s` here) and refuse arming in every mode until
    then, answering MAV_RESULT_FAILED and saying why in a "PreArm: ..." STATUSTEXT (severity
    CRITICAL), which ArduPilot also repeats every 30 s while the checks fail. Mode changes are
    accepted while disarmed, whatever the mode needs (ArduPilot checks a mode's needs only when
    armed), so an accepted GUIDED says nothing about readiness; and the end of the boot forces
    STABILIZE once, so GUIDED must be set again after it. The SYS_STATUS pre-arm bit covers the
    GPS/EKF checks only in the modes that need a position: in STABILIZE it is set at GPS fix,
    before arming is possible.
    """

    name = "ardupilot"
    autopilot = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    boot_time_s = BOOT_TIME_S[name]
    accepted_frames = (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_OFFSET_NED, mav.MAV_FRAME_BODY_NED,
                       mav.MAV_FRAME_BODY_OFFSET_NED)
    MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 7: "CIRCLE",
             9: "LAND", 16: "POSHOLD", 17: "BRAKE", 21: "SMART_RTL", 23: "FOLLOW"}
    STABILIZE, ALT_HOLD, GUIDED, LOITER, RTL, LAND, POSHOLD, BRAKE = 0, 2, 4, 5, 6, 9, 16, 17
    POSITION_MODES = {3, 4, 5, 6, 7, 16, 17, 21, 23}
    ARMABLE_MODES = {0, 1, 2, 4, 5, 16}
    PILOT_THROTTLE_MODES = {2, 5, 16}  # ALT_HOLD, LOITER, POSHOLD: the throttle stick is a climb rate
    guid_timeout_s = 3.0  # GUID_TIMEOUT
    # The pilot's climb rate (ArduCopter get_pilot_desired_climb_rate): PILOT_SPEED_UP 250 cm/s,
    # PILOT_SPEED_DN 0 = the same as up, THR_DZ 100 of 1000 around mid-stick. SITL was seen to
    # sink at about 2.5 m/s in LOITER with the stick at rest ("SIM Hit ground at 2.48 m/s").
    pilot_speed_up = 2.5
    pilot_speed_dn = 2.5
    throttle_deadzone = 100.0
    wpnav_speed_dn = 1.5  # WPNAV_SPEED_DN: the descent limit of the autopilot's own modes
    rc_override_time_s = 3.0  # RC_OVERRIDE_TIME: an override lapses back to the RC input after it
    RC_THROTTLE_AT_REST = 1000  # SITL's RC3 with nobody at the sticks
    prearm_display_period_s = 30.0  # how often ArduPilot repeats a failing pre-arm check
    prearm_first_report_s = 4.0  # ...and when it first says it after start-up
    SEVERITY_CRITICAL, SEVERITY_INFO = mav.MAV_SEVERITY_CRITICAL, mav.MAV_SEVERITY_INFO

    def __init__(self, sim: Multicopter, boot_time_s: float | None = None) -> None:
        super().__init__(sim, boot_time_s)
        self.mode = self.STABILIZE
        self.velocity_timeout_s = self.guid_timeout_s
        self.land_speed = 0.5
        self.boot_announced = False
        self.rc_throttle_us = self.RC_THROTTLE_AT_REST
        self.rc_override_us: int | None = None
        self.rc_override_time = -math.inf
        self.texts: list[tuple[int, str]] = []  # STATUSTEXTs to send, (severity, text)
        self.next_prearm_report = self.prearm_first_report_s

    @property
    def custom_mode(self) -> int:
        return self.mode

    @property
    def mode_name(self) -> str:
        return self.MODES.get(self.mode, str(self.mode))

    def say(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))
        self.events.append(text)

    # -- readiness ---------------------------------------------------------------------------
    def gps_ok(self, now: float) -> bool:
        return now >= 0.25 * self.boot_time_s

    def prearm_ok(self, now: float) -> bool:
        """The SYS_STATUS pre-arm bit: GPS/EKF count only in modes that need a position."""
        return self.ready(now) if self.mode in self.POSITION_MODES else self.gps_ok(now)

    def prearm_failure(self, now: float) -> str | None:
        """Why arming is refused now, in any mode, or None once the checks pass. The boot passes
        through the phases ArduCopter SITL does (GPS fix at about a quarter of it, EKF origin at
        about half, the EKF using GPS at the end), each with the check that fails then."""
        if self.ready(now):
            return None
        if not self.gps_ok(now):
            return "PreArm: GPS 1: Bad fix"
        if now < 0.5 * self.boot_time_s:
            return "PreArm: EKF3 waiting for GPS config data"
        return "PreArm: Need Position Estimate"

    def _finish_boot(self, now: float) -> None:
        """Boot completion forces STABILIZE once, when the position becomes ready. Every request
        that depends on readiness runs this first, so a GUIDED accepted at the instant of
        readiness is not overturned by the watchdog's next tick."""
        if self.boot_announced or not self.ready(now):
            return
        self.boot_announced = True
        if not self.armed:
            self.mode = self.STABILIZE
            self.behaviour = Behaviour.IDLE
            self.events.append("boot complete: mode STABILIZE")

    # -- the pilot's throttle ----------------------------------------------------------------
    def rc_override(self, throttle_us: int | None, now: float) -> None:
        """An RC_CHANNELS_OVERRIDE of RC3 (None releases it to the RC input)."""
        self.rc_override_us = throttle_us
        self.rc_override_time = now if throttle_us is not None else -math.inf

    def throttle_us(self, now: float) -> int:
        if self.rc_override_us is not None and now - self.rc_override_time <= self.rc_override_time_s:
            return self.rc_override_us
        return self.rc_throttle_us

    def pilot_climb_rate(self, now: float) -> float:
        """Climb rate (m/s, up positive) the throttle stick asks for in a pilot-controlled mode."""
        control = min(max((self.throttle_us(now) - 1000.0), 0.0), 1000.0)  # RC3_MIN 1000, RC3_MAX 2000
        top, bottom = 500.0 + self.throttle_deadzone, 500.0 - self.throttle_deadzone
        if control < bottom:
            return -self.pilot_speed_dn * (bottom - control) / bottom
        if control > top:
            return self.pilot_speed_up * (control - top) / (1000.0 - top)
        return 0.0

    def _pilot_command(self, now: float) -> Command:
        st = self.sim.state
        climb = self.pilot_climb_rate(now)
        error = self.hold_position - st.position_ned
        velocity = self.sim.limits.position_gain * error
        if climb != 0.0:
            velocity[2] = -climb
            self.hold_position[2] = st.position_ned[2]  # stick back at mid holds the altitude reached
        return Command(velocity_ned=velocity, yaw=self.hold_yaw)

    def command(self, now: float) -> Command:
        if self.armed and self.behaviour == Behaviour.PILOT:
            return self._pilot_command(now)
        cmd = super().command(now)
        cmd.velocity_ned = np.asarray(cmd.velocity_ned, dtype=float).copy()
        cmd.velocity_ned[2] = min(cmd.velocity_ned[2], self.wpnav_speed_dn)
        return cmd

    def _mode_behaviour(self) -> str:
        if self.mode == self.RTL:
            return Behaviour.RETURN
        if self.mode == self.LAND:
            return Behaviour.LAND
        if self.mode in self.PILOT_THROTTLE_MODES:
            return Behaviour.PILOT
        return Behaviour.HOLD

    # -- requests ----------------------------------------------------------------------------
    def set_mode_from_custom(self, custom_mode: int, now: float) -> int:
        self._finish_boot(now)
        mode = int(custom_mode)
        if mode not in self.MODES:
            return mav.MAV_RESULT_DENIED
        if self.armed and mode in self.POSITION_MODES and not self.ready(now):
            return mav.MAV_RESULT_FAILED  # "requires position": checked only when armed
        self.mode = mode
        if mode == self.GUIDED:
            self.setpoint = None  # a fresh GUIDED holds until a new setpoint arrives
        self._behave(self._mode_behaviour())
        self.events.append(f"mode {self.mode_name}")
        return mav.MAV_RESULT_ACCEPTED

    def set_mode(self, base_mode: int, custom_main: int, custom_sub: int, now: float) -> int:
        if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mav.MAV_RESULT_UNSUPPORTED
        return self.set_mode_from_custom(int(custom_main), now)

    def arm_request(self, now: float) -> int:
        self._finish_boot(now)
        reason = self.prearm_failure(now)
        if reason is None and self.mode not in self.ARMABLE_MODES:
            reason = "Arm: Mode not armable"
        if reason is not None:
            self.say(self.SEVERITY_CRITICAL, reason)
            return mav.MAV_RESULT_FAILED
        self.arm(now)
        self.behaviour = Behaviour.PILOT if self.mode in self.PILOT_THROTTLE_MODES else Behaviour.HOLD
        return mav.MAV_RESULT_ACCEPTED

    def takeoff(self, altitude_rel: float, now: float, home_alt: float = 0.0, default_alt: float = 2.5) -> int:
        if self.mode != self.GUIDED or not self.armed or not self.sim.state.on_ground:
            return mav.MAV_RESULT_FAILED
        if not math.isfinite(altitude_rel) or altitude_rel <= 0:
            return mav.MAV_RESULT_DENIED
        self.takeoff_altitude = float(altitude_rel)
        self._hold_here()
        self.behaviour = Behaviour.TAKEOFF
        self.events.append(f"takeoff to {self.takeoff_altitude:.1f} m")
        return mav.MAV_RESULT_ACCEPTED

    def on_setpoint(self, sp: Setpoint, now: float) -> None:
        if self.mode != self.GUIDED or not self.armed:
            return  # ignored outside GUIDED, as ArduPilot does
        self.setpoint, self.last_setpoint_time = sp, now
        self.behaviour = Behaviour.EXTERNAL  # also cancels a takeoff still climbing

    def watchdog(self, now: float) -> None:
        if not self.ready(now):
            if not self.armed and now >= self.next_prearm_report:
                self.next_prearm_report = now + self.prearm_display_period_s
                reason = self.prearm_failure(now)
                if reason:
                    self.say(self.SEVERITY_CRITICAL, reason)
            return
        self._finish_boot(now)
        sp = self.setpoint
        if (self.mode == self.GUIDED and self.behaviour == Behaviour.EXTERNAL and sp is not None
                and sp.position is None and now - self.last_setpoint_time > self.guid_timeout_s):
            self.events.append("GUIDED velocity timeout: stopping")
            self.setpoint = None
            self._hold_here()
            self.behaviour = Behaviour.HOLD


def make_personality(name: str, sim: Multicopter, boot_time_s: float | None = None) -> Personality:
    if name == "px4":
        return PX4(sim, boot_time_s)
    if name == "ardupilot":
        return ArduCopter(sim, boot_time_s)
    raise ValueError(f"unknown autopilot {name!r}; use px4 or ardupilot")
