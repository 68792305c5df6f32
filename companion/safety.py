"""The last word before a setpoint leaves (SafetyGovernor): clamps, geofence, setpoint
time-to-live, the target-lost ladder, operator takeover, link loss, and non-finite values.

It never repeats an old command: when in doubt the velocity is zero, and escalation is
explicit (hold, then return or land). A mode change made by anyone else releases control for
good: any change away from OFFBOARD (PX4) or GUIDED (ArduPilot) stops the setpoints and they are
never resumed automatically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .control import VelocitySetpoint

CONTINUE, HOLD, RETURN, LAND, RELEASE, RESUME = "continue", "hold", "return", "land", "release", "resume"


@dataclass(frozen=True)
class SafetyConfig:
    max_speed: float = 12.0
    max_vertical_speed: float = 3.0
    max_yaw_rate_deg: float = 90.0
    geofence_radius_m: float = 200.0
    min_altitude_m: float = 3.0
    max_altitude_m: float = 60.0
    setpoint_ttl_s: float = 0.5  # a stalled pipeline gives zero velocity within this
    coast_s: float = 2.0  # target lost: fly the filter's prediction this long (an occluder, a bridge)
    stop_s: float = 4.0  # then zero velocity until here
    hold_s: float = 12.0  # then Hold until here, then the final action
    lost_action: str = "return"  # return | land | hold
    link_timeout_s: float = 2.0
    low_battery_pct: float = 20.0  # below this remaining charge the follow ends (0: never); PX4 warns at 15%
    low_battery_action: str = "return"  # return | land

    def __post_init__(self) -> None:
        if not 0 < self.setpoint_ttl_s <= 1.0:
            raise ValueError("setpoint_ttl_s must be in (0, 1] s")
        if not self.coast_s <= self.stop_s <= self.hold_s:
            raise ValueError("the lost ladder needs coast_s <= stop_s <= hold_s")
        if self.lost_action not in (RETURN, LAND, HOLD):
            raise ValueError(f"lost_action must be return, land or hold, got {self.lost_action!r}")
        if self.low_battery_action not in (RETURN, LAND):
            raise ValueError(f"low_battery_action must be return or land, got {self.low_battery_action!r}")
        if not 0.0 <= self.low_battery_pct < 100.0:
            raise ValueError(f"low_battery_pct must be in [0, 100), got {self.low_battery_pct}")


@dataclass
class SafetyEvent:
    t: float
    kind: str
    detail: str

    def to_dict(self) -> dict:
        return {"t": round(self.t, 3), "kind": self.kind, "detail": self.detail}


@dataclass
class SafetyInputs:
    now: float
    setpoint: VelocitySetpoint | None
    pipeline_time: float | None  # when the vision pipeline last produced a result
    target_time: float | None  # when the target was last measured (accepted by the filter)
    vehicle_ned: np.ndarray
    follow_mode_active: bool  # the autopilot is in OFFBOARD / GUIDED
    last_heartbeat: float | None  # when the autopilot was last heard from (heartbeat or telemetry)
    mode_time: float | None = None  # when the flight mode was last reported (None: take it as current)
    companion_mode_active: bool | None = None  # a mode the companion chose (follow, its hold); None: not known
    battery_pct: float | None = None  # the autopilot's remaining charge; None: not reported


@dataclass
class SafetyGovernor:
    cfg: SafetyConfig = field(default_factory=SafetyConfig)
    events: list[SafetyEvent] = field(default_factory=list)
    released: bool = False
    link_lost: bool = False
    escalated: str = CONTINUE
    commanded_exit: bool = False  # the companion itself put the vehicle in Hold (lost ladder)
    _started_at: float | None = None  # a target never measured counts as lost from the first decision
    _lost_at: float | None = None  # when the link was found lost
    _hold_at: float | None = None  # when the companion's own Hold was commanded (see held())
    _active_flags: set = field(default_factory=set)

    def held(self, now: float) -> None:
        """The companion has just commanded its own Hold: a heartbeat from before this moment may
        still show the follow mode, and must not be read as someone else's mode change."""
        self.commanded_exit, self._hold_at = True, now

    def operator_took_over(self, now: float, detail: str) -> None:
        """Someone else took the vehicle before the follow began (during the climb or the search for
        the target): released for good, as a takeover during the follow is."""
        self.released = True
        self._event(now, "takeover", detail)

    def _event(self, now: float, kind: str, detail: str, once: bool = True) -> None:
        if once and kind in self._active_flags:
            return
        self._active_flags.add(kind)
        self.events.append(SafetyEvent(now, kind, detail))

    def _clear(self, kind: str) -> None:
        self._active_flags.discard(kind)

    def decide(self, x: SafetyInputs) -> tuple[VelocitySetpoint | None, str]:
        """(setpoint to send or None to send nothing, action). Once released, nothing is ever sent."""
        cfg = self.cfg
        if self.released:
            return None, RELEASE
        if x.last_heartbeat is None or x.now - x.last_heartbeat > cfg.link_timeout_s:
            if not self.link_lost:
                self.link_lost, self._lost_at = True, x.now
                self._event(x.now, "link_lost", f"nothing heard from the autopilot for {cfg.link_timeout_s:.1f} s")
            return None, CONTINUE
        if self.link_lost and x.mode_time is not None and self._lost_at is not None and x.mode_time <= self._lost_at:
            # heard again, but its mode is from before the loss: the autopilot has most likely failed
            # safe meanwhile; nothing is sent until a fresh heartbeat says which mode it is in
            return None, CONTINUE
        if self.link_lost:
            self.link_lost = False
            self._clear("link_lost")
            self._event(x.now, "link_restored", "autopilot heartbeat back", once=False)
        if self._started_at is None:
            self._started_at = x.now
        lost_for = x.now - (x.target_time if x.target_time is not None else self._started_at)
        if cfg.low_battery_pct > 0 and x.battery_pct is not None and x.battery_pct < cfg.low_battery_pct \
                and (x.follow_mode_active or self.commanded_exit):
            # the battery decides before the target does: hand back to the autopilot's return or landing
            self._event(x.now, "low_battery", f"battery {x.battery_pct:.0f}% below {cfg.low_battery_pct:.0f}%: "
                                              f"{cfg.low_battery_action}")
            self.escalated = cfg.low_battery_action
            return None, cfg.low_battery_action
        if self.commanded_exit:  # in our own Hold: escalate, or resume when the target is back
            if x.companion_mode_active is False and (x.mode_time is None or self._hold_at is None
                                                     or x.mode_time > self._hold_at):
                # someone else changed the mode while we held: theirs for good (a resume would take it back)
                self.released = True
                self._event(x.now, "takeover", "the autopilot left the companion's hold: control released for good")
                return None, RELEASE
            if lost_for > cfg.hold_s:
                self._event(x.now, "target_lost_final", f"target lost for {cfg.hold_s:.0f} s: {cfg.lost_action}")
                self.escalated = cfg.lost_action
                return None, cfg.lost_action
            if lost_for <= cfg.coast_s and x.pipeline_time is not None and x.now - x.pipeline_time <= cfg.setpoint_ttl_s:
                self._event(x.now, "target_reacquired", "target seen again: resuming", once=False)
                for kind in ("target_lost_stop", "target_lost_hold"):
                    self._clear(kind)
                return None, RESUME
            return None, HOLD
        if not x.follow_mode_active:
            self.released = True
            self._event(x.now, "takeover", "the autopilot left the follow mode: control released for good")
            return None, RELEASE

        # geofence: outside the cylinder and altitude band around home -> return
        n, e, d = (float(v) for v in x.vehicle_ned)
        radius, altitude = math.hypot(n, e), -d
        if radius > cfg.geofence_radius_m or altitude > cfg.max_altitude_m:
            self._event(x.now, "geofence", f"outside the fence: {radius:.0f} m from home, {altitude:.0f} m up")
            self.escalated = RETURN
            return VelocitySetpoint.zero(), RETURN

        # the lost ladder runs on the time since the target was last measured, whatever the cause
        # (occlusion, a tracker that lost it, a dead camera or a stalled pipeline)
        if lost_for > cfg.hold_s:
            self._event(x.now, "target_lost_final", f"target lost for {cfg.hold_s:.0f} s: {cfg.lost_action}")
            self.escalated = cfg.lost_action
            return VelocitySetpoint.zero(), cfg.lost_action
        if lost_for > cfg.stop_s:
            self._event(x.now, "target_lost_hold", "target lost: holding position")
            return VelocitySetpoint.zero(), HOLD
        if x.pipeline_time is None or x.now - x.pipeline_time > cfg.setpoint_ttl_s:
            self._event(x.now, "stale", f"no vision result for {cfg.setpoint_ttl_s:.1f} s: zero velocity")
            return VelocitySetpoint.zero(), CONTINUE
        self._clear("stale")
        if lost_for > cfg.coast_s:
            self._event(x.now, "target_lost_stop", "target lost: stopping")
            return VelocitySetpoint.zero(), CONTINUE
        for kind in ("target_lost_stop", "target_lost_hold"):
            self._clear(kind)
        sp = x.setpoint
        if sp is None or not sp.finite():
            self._event(x.now, "non_finite", "controller output was missing or not finite: zero velocity")
            return VelocitySetpoint.zero(), CONTINUE
        self._clear("non_finite")
        action = CONTINUE

        # clamps, and no descent below the minimum altitude
        speed = math.hypot(sp.north, sp.east)
        scale = min(1.0, cfg.max_speed / speed) if speed > 0 else 1.0
        down = float(np.clip(sp.down, -cfg.max_vertical_speed, cfg.max_vertical_speed))
        if altitude < cfg.min_altitude_m and down > 0:
            down = 0.0
        max_rate = math.radians(cfg.max_yaw_rate_deg)
        out = VelocitySetpoint(sp.north * scale, sp.east * scale, down, float(np.clip(sp.yaw_rate, -max_rate, max_rate)))
        return out, action
