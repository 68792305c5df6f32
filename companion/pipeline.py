"""The follow pipeline without I/O: box filter -> camera geometry -> ground filter -> controller ->
safety governor, driven by explicit inputs (a measurement, a setpoint tick).

Live missions and replays both run this class. Every input that reaches it is recorded, in the
order it was applied (the mission holds one lock around each call and its recording), so a
replay that feeds the recorded inputs back gets the recorded setpoints bit for bit; a replay
that reruns the tracker changes only the boxes and shows what that does downstream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .control import FollowConfig, FollowController, VelocitySetpoint
from .filter import BoxFilter, FilterConfig, GroundFilter
from .geometry import CameraModel
from .gimbal import GimbalAttitude
from .safety import HOLD, LAND, RELEASE, RESUME, RETURN, SafetyConfig, SafetyGovernor, SafetyInputs

Box = tuple[float, float, float, float]

# what the mission must do on the link after a tick (None: nothing beyond sending the setpoint)
CMD_HOLD, CMD_RESUME, CMD_RETURN, CMD_LAND, CMD_RELEASE = "hold", "resume", "return", "land", "release"


@dataclass(frozen=True)
class Pose:
    """The vehicle's position and attitude at one instant (a frame's capture time), and the
    gimbal's reported attitude then, where one reports (None: the camera model's fixed mount).

    The gimbal goes into the recording with the pose (only when there is one, so recordings of
    flights without a gimbal are as before), so a replay computes the same ground points."""

    position_ned: tuple[float, float, float]
    roll: float
    pitch: float
    yaw: float
    gimbal: GimbalAttitude | None = None

    @classmethod
    def of(cls, state: Any, gimbal: GimbalAttitude | None = None) -> "Pose":
        return cls(tuple(float(v) for v in state.position_ned), float(state.roll), float(state.pitch),
                   float(state.yaw), gimbal)

    def camera_attitude(self) -> tuple[float, float, float] | None:
        """The camera's earth-frame (roll, pitch, yaw) from the gimbal; None: use the fixed mount."""
        return None if self.gimbal is None else self.gimbal.earth(self.yaw)

    def to_dict(self) -> dict:
        out = {"position_ned": list(self.position_ned), "roll": self.roll, "pitch": self.pitch, "yaw": self.yaw}
        if self.gimbal is not None:
            out["gimbal"] = self.gimbal.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> "Pose":
        gimbal = data.get("gimbal")  # absent: no gimbal reported (and every recording from before gimbals)
        return cls(tuple(float(v) for v in data["position_ned"]), float(data["roll"]), float(data["pitch"]),
                   float(data["yaw"]), None if gimbal is None else GimbalAttitude.from_dict(gimbal))


@dataclass(frozen=True)
class TickInputs:
    """What one setpoint tick reads from the outside world."""

    now: float
    dt: float
    position_ned: tuple[float, float, float]
    yaw: float
    follow_mode_active: bool
    last_heartbeat: float | None  # when the autopilot was last heard from (heartbeat or telemetry)
    mode_time: float | None = None  # when its flight mode was last reported (its heartbeat); None: not known
    companion_mode_active: bool | None = None  # a mode the companion chose (follow, its hold); None: not known
    battery_pct: float | None = None  # the remaining charge the autopilot reports; None: not reported

    def to_dict(self) -> dict:
        return {"now": self.now, "dt": self.dt, "position_ned": list(self.position_ned), "yaw": self.yaw,
                "follow_mode_active": self.follow_mode_active, "last_heartbeat": self.last_heartbeat,
                "mode_time": self.mode_time, "companion_mode_active": self.companion_mode_active,
                "battery_pct": self.battery_pct}

    @classmethod
    def from_dict(cls, data: Mapping) -> "TickInputs":
        hb, mode = data["last_heartbeat"], data.get("mode_time")  # recordings before mode_time: not known
        ours, battery = data.get("companion_mode_active"), data.get("battery_pct")  # older recordings: not known
        return cls(float(data["now"]), float(data["dt"]), tuple(float(v) for v in data["position_ned"]),
                   float(data["yaw"]), bool(data["follow_mode_active"]), None if hb is None else float(hb),
                   None if mode is None else float(mode), None if ours is None else bool(ours),
                   None if battery is None else float(battery))


@dataclass(frozen=True)
class TickOutcome:
    setpoint: VelocitySetpoint | None  # what goes to the vehicle (None: send nothing)
    action: str  # the governor's action
    command: str | None  # a link command the mission must issue (hold, resume, return, land, release)
    target_estimate: tuple[float, float, float, float] | None  # ground filter n, e, vn, ve at `now`


@dataclass(frozen=True)
class MeasureOutcome:
    accepted: bool  # the box filter took the box
    ground_point: tuple[float, float] | None  # where the box's foot meets the ground
    ground_accepted: bool  # the ground filter took the point (the target counts as measured)


def setpoint_to_list(sp: VelocitySetpoint | None) -> list[float] | None:
    return None if sp is None else [sp.north, sp.east, sp.down, sp.yaw_rate]


class FollowPipeline:
    def __init__(self, camera: CameraModel, follow: FollowConfig, safety: SafetyConfig,
                 filter_cfg: FilterConfig) -> None:
        self.camera = camera
        self.filter_cfg = filter_cfg
        self.box_filter = BoxFilter(filter_cfg)
        self.ground_filter = GroundFilter(filter_cfg)
        self.controller = FollowController(follow)
        self.governor = SafetyGovernor(safety)
        self.pipeline_time: float | None = None  # capture time of the newest frame processed
        self.target_time: float | None = None  # capture time of the newest accepted ground measurement

    def retarget(self) -> None:
        """A new target box from the operator: the old box track says nothing about it, and the
        ground estimate re-seeds on the new target's first point unless that agrees with it."""
        self.box_filter = BoxFilter(self.filter_cfg)
        self.ground_filter.retarget()

    def activate(self, vehicle_velocity_ned) -> None:
        self.controller.activate(np.asarray(vehicle_velocity_ned, dtype=float))

    def measure(self, capture_time: float, box: Box | None, score: float, pose: Pose,
                found: bool = True) -> MeasureOutcome:
        """One processed frame: `box` None means the tracker gave nothing usable for it.

        `found` False (the tracker kept its box without seeing the target) reaches the box
        filter only, never the ground filter: a box held still in the image is a ground point
        that moves with the vehicle, and fusing it made a lost target look like one fleeing at
        the vehicle's own speed, which the controller chased and the lost ladder never stopped.
        """
        self.pipeline_time = capture_time
        outcome = self._fuse(capture_time, box, score, pose, found)
        if outcome.ground_point is None:  # no sighting reached the ground filter this frame
            self.ground_filter.miss()
        return outcome

    def _fuse(self, capture_time: float, box: Box | None, score: float, pose: Pose, found: bool) -> MeasureOutcome:
        if box is None or not self.box_filter.update(tuple(box), score, capture_time, found=found):
            return MeasureOutcome(False, None, False)
        if not found:
            return MeasureOutcome(True, None, False)
        u, v = self.camera.box_foot(self.box_filter.box_at(capture_time))
        position = np.asarray(pose.position_ned, dtype=float)
        point = self.camera.ground_point(u, v, position, pose.roll, pose.pitch, pose.yaw,
                                         camera_attitude=pose.camera_attitude())
        if point is None:
            return MeasureOutcome(True, None, False)
        height = max(-float(position[2]), 1.0)
        ok = self.ground_filter.update(point, capture_time, measurement_std=0.02 * height + 0.3)
        if ok:
            self.target_time = capture_time
        return MeasureOutcome(True, (float(point[0]), float(point[1])), bool(ok))

    def search_box(self, capture_time: float) -> Box | None:
        """Where the tracker should look in a frame captured at `capture_time`: the box filter's
        prediction, smoothed in size and coasting through rejected boxes, while it has had a
        measurement within max_coast_s. None (the tracker looks around its own last answer) when
        guidance is off, the filter has nothing fresh to say or predicts the target out of the image."""
        bf = self.box_filter
        if not self.filter_cfg.guide_tracker or bf.last_update is None:
            return None
        if capture_time - bf.last_update > self.filter_cfg.max_coast_s:
            return None
        x, y, w, h = bf.box_at(capture_time)
        if not all(math.isfinite(v) for v in (x, y, w, h)) or w <= 1.0 or h <= 1.0:
            return None
        if not (0.0 <= x + w / 2 < self.camera.width and 0.0 <= y + h / 2 < self.camera.height):
            return None  # predicted out of the image: nothing there to search
        return x, y, w, h

    def tick(self, x: TickInputs) -> TickOutcome:
        position = np.asarray(x.position_ned, dtype=float)
        setpoint: VelocitySetpoint | None = None
        estimate = None
        if self.ground_filter.initialised:
            est = self.ground_filter.state_at(x.now)
            estimate = tuple(float(v) for v in est)
            try:
                setpoint = self.controller.update(x.dt, position, x.yaw, est[:2], est[2:])
            except (ValueError, FloatingPointError):
                setpoint = None
        out, action = self.governor.decide(SafetyInputs(x.now, setpoint, self.pipeline_time, self.target_time,
                                                        position, x.follow_mode_active, x.last_heartbeat,
                                                        x.mode_time, x.companion_mode_active, x.battery_pct))
        if setpoint is not None and out != setpoint:
            # The governor overrode the controller (zero, clamp, nothing sent): its rate limiter must
            # start from what the vehicle was told, or the first setpoint after a resume jumps.
            self.controller.activate([out.north, out.east, out.down] if out is not None else [0.0, 0.0, 0.0])
        return TickOutcome(out, action, self._command(action, x.now), estimate)  # type: ignore[arg-type]

    def _command(self, action: str, now: float) -> str | None:
        if action == RELEASE:
            return CMD_RELEASE
        if action == HOLD and not self.governor.commanded_exit:
            self.governor.held(now)
            return CMD_HOLD
        if action == RESUME:
            self.governor.commanded_exit = False
            return CMD_RESUME
        if action == RETURN:
            return CMD_RETURN
        if action == LAND:
            return CMD_LAND
        return None
