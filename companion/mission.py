"""The follow-target mission: connect -> ready -> (arm, take off) -> acquire -> follow <-> lost ->
hold -> return/land -> done, released for good on operator takeover.

Two loops share the newest target estimate: the vision loop (frames -> tracker -> box filter ->
camera geometry -> ground filter) runs as fast as the tracker allows; the setpoint loop runs at
a fixed rate (default 20 Hz) from the ground filter's prediction, through the controller and
the safety governor, whatever the tracker's speed. The report measures what users care about.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from tracker.base import iou

from .control import FollowConfig, FollowController, VelocitySetpoint
from .filter import BoxFilter, FilterConfig, GroundFilter
from .geometry import CameraModel
from .safety import (CONTINUE, HOLD, LAND, RELEASE, RESUME, RETURN, SafetyConfig, SafetyEvent, SafetyGovernor,
                     SafetyInputs)
from .sources import Frame, FrameSource
from .vehicle.base import LinkError, VehicleLink

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MissionConfig:
    seconds: float = 60.0
    takeoff: bool = True
    end_action: str = "hold"  # hold | return | land
    setpoint_hz: float = 20.0
    initial_box: tuple[float, float, float, float] | None = None  # else the simulator's announced target
    follow: FollowConfig = field(default_factory=FollowConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    ready_timeout_s: float = 120.0

    def __post_init__(self) -> None:
        if self.setpoint_hz < 10:
            raise ValueError("setpoint_hz must be >= 10")
        if self.end_action not in ("hold", "return", "land"):
            raise ValueError(f"end_action must be hold, return or land, got {self.end_action!r}")


def _interval_stats(times: np.ndarray) -> dict:
    """Setpoint period statistics: the jitter a fixed-rate stream should keep small."""
    if len(times) < 3:
        return {"p50": None, "p99": None, "std": None}
    d = np.diff(times) * 1e3
    return {"p50": float(np.percentile(d, 50)), "p99": float(np.percentile(d, 99)), "std": float(d.std())}


class TruthTracker:
    """The simulator's true box as the tracker, so control can be judged apart from tracking."""

    name = "truth"

    def init(self, frame: np.ndarray, box) -> None:
        pass

    def update_from_truth(self, truth) -> tuple[tuple[float, float, float, float] | None, float]:
        if truth is None or truth.box is None or truth.visibility < 0.3:
            return None, 0.0
        return truth.box, 1.0


@dataclass
class _Shared:
    lock: threading.Lock = field(default_factory=threading.Lock)
    pipeline_time: float | None = None
    target_time: float | None = None
    last_frame_capture: float | None = None
    truth: object = None


class Mission:
    def __init__(self, link: VehicleLink, source: FrameSource, tracker, camera: CameraModel,
                 cfg: MissionConfig | None = None, gcs=None) -> None:
        self.link, self.source, self.tracker, self.camera = link, source, tracker, camera
        self.gcs = gcs  # GroundStationInterface: camera-tracking commands and status
        self.cfg = cfg or MissionConfig()
        self.box_filter = BoxFilter(self.cfg.filter)
        self.ground_filter = GroundFilter(self.cfg.filter)
        self.controller = FollowController(self.cfg.follow)
        self.governor = SafetyGovernor(self.cfg.safety)
        self.shared = _Shared()
        self.stop = threading.Event()
        self.end_state = "not started"
        self.t0 = time.monotonic()
        # measurements for the report
        self.frames = 0
        self.in_view: list[bool] = []
        self.ious: list[float] = []
        self.distance_errors: list[float] = []
        self.height_errors: list[float] = []
        self.latencies: list[float] = []
        self.setpoint_times: list[float] = []
        self._latency_capture: float | None = None
        self.phase = "connect"

    def t(self) -> float:
        return time.monotonic() - self.t0

    def event(self, kind: str, detail: str) -> None:
        self.governor.events.append(SafetyEvent(time.monotonic(), kind, detail))
        log.info("%s: %s", kind, detail)

    # -- phases ------------------------------------------------------------------------------
    def run(self) -> dict:
        try:
            self.phase = "connect"
            self.link.connect()
            self.phase = "ready"
            self.link.wait_ready(self.cfg.ready_timeout_s)
            if self.cfg.takeoff:
                self.phase = "takeoff"
                self.link.arm_and_takeoff(self.cfg.follow.height_m)
            self.phase = "acquire"
            first = self._acquire(timeout=15.0)
            self.phase = "follow"
            self.controller.activate(self.link.snapshot().velocity_ned)
            self.link.start_follow()
            self._follow(first)
        except LinkError as exc:
            self.event("link_error", str(exc))
            self.end_state = f"failed in {self.phase}: {exc}"
        finally:
            self.stop.set()
        return self.report()

    def _acquire(self, timeout: float) -> Frame:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            frame = self.source.read()
            if frame is None:
                time.sleep(0.01)
                continue
            requested = self.gcs.take_requested_box() if self.gcs is not None else None
            box = requested or self.cfg.initial_box or (frame.truth.box if frame.truth is not None else None)
            if box is None:
                continue
            self.tracker.init(frame.image, box)
            self._fuse(frame, box, 1.0)
            with self.shared.lock:
                self.shared.pipeline_time = frame.capture_time
                self.shared.truth = frame.truth
            log.info("target acquired at %s", [round(v, 1) for v in box])
            return frame
        raise LinkError("no target to acquire: give --box, or use a simulated source that announces the target")

    def _follow(self, first: Frame) -> None:
        streamer = threading.Thread(target=self._setpoint_loop, name="setpoints", daemon=True)
        streamer.start()
        deadline = time.monotonic() + self.cfg.seconds
        try:
            while time.monotonic() < deadline and not self.stop.is_set():
                frame = self.source.read()
                if frame is None:
                    time.sleep(0.002)
                    continue
                if self.gcs is not None and self._ground_station(frame):
                    break
                self._process(frame)
        finally:
            self.stop.set()
            streamer.join(timeout=2.0)
        if self.end_state == "not started":
            self._finish(self.cfg.end_action, "mission time elapsed")

    def _ground_station(self, frame: Frame) -> bool:
        """Obey the ground station: a new rectangle re-initialises the tracker; stop ends following."""
        if self.gcs.stop_requested:
            self.stop.set()
            self._finish(HOLD, "the ground station stopped tracking")
            self.end_state = "stopped by ground station"
            return True
        box = self.gcs.take_requested_box()
        if box is not None:
            self.tracker.init(frame.image, box)
            self.box_filter = BoxFilter(self.cfg.filter)
            self._fuse(frame, box, 1.0)
            self.event("retarget", f"ground station selected {[round(v) for v in box]}")
        recent = self.box_filter.last_update is not None and frame.capture_time - self.box_filter.last_update < 0.5
        self.gcs.stream_status(self.box_filter.box_at(frame.capture_time) if recent else None)
        return False

    def _finish(self, action: str, why: str) -> None:
        try:
            if action == RETURN:
                self.link.return_home()
            elif action == LAND:
                self.link.land()
            elif action == HOLD:
                self.link.hold()
        except LinkError as exc:
            self.event("end_action_failed", f"{action}: {exc}")
        self.end_state = {"hold": "hold", "return": "returning", "land": "landing"}.get(action, action)
        log.info("mission end: %s (%s)", self.end_state, why)

    # -- vision ------------------------------------------------------------------------------
    def _process(self, frame: Frame) -> None:
        if isinstance(self.tracker, TruthTracker):
            box, score = self.tracker.update_from_truth(frame.truth)
        else:
            result = self.tracker.update(frame.image)
            box, score = (result.box if result.valid else None), result.score
            if frame.truth is not None and frame.truth.box is not None:
                self.ious.append(iou(result.box, frame.truth.box))
        self.frames += 1
        if frame.truth is not None:
            self.in_view.append(bool(frame.truth.in_view))
            if isinstance(self.tracker, TruthTracker) and frame.truth.box is not None:
                self.ious.append(1.0)
        if box is not None:
            self._fuse(frame, box, score)
        with self.shared.lock:
            self.shared.pipeline_time = frame.capture_time
            self.shared.truth = frame.truth

    def _fuse(self, frame: Frame, box, score: float) -> None:
        t = frame.capture_time
        if not self.box_filter.update(tuple(box), score, t):
            return
        # the vehicle's attitude and position when the frame was captured, not the newest ones
        state = self.link.state_at(t) if hasattr(self.link, "state_at") else self.link.snapshot()
        u, v = self.camera.box_foot(self.box_filter.box_at(t))
        point = self.camera.ground_point(u, v, state.position_ned, state.roll, state.pitch, state.yaw)
        if point is None:
            return
        height = max(-float(state.position_ned[2]), 1.0)
        if self.ground_filter.update(point, t, measurement_std=0.02 * height + 0.3):
            with self.shared.lock:
                self.shared.target_time = t
                self.shared.last_frame_capture = t

    # -- setpoints ---------------------------------------------------------------------------
    def _setpoint_loop(self) -> None:
        period = 1.0 / self.cfg.setpoint_hz
        next_tick = time.monotonic()
        last = next_tick
        while not self.stop.is_set():
            now = time.monotonic()
            if now < next_tick:
                time.sleep(next_tick - now)
                continue
            next_tick += period
            if next_tick < now:  # after a stall: no catch-up burst
                next_tick = now + period
            dt, last = now - last, now
            self._tick(now, dt)

    def _tick(self, now: float, dt: float) -> None:
        state = self.link.snapshot()
        with self.shared.lock:
            pipeline_time, target_time = self.shared.pipeline_time, self.shared.target_time
            capture, truth = self.shared.last_frame_capture, self.shared.truth
        setpoint: VelocitySetpoint | None = None
        if self.ground_filter.initialised:
            est = self.ground_filter.state_at(now)
            try:
                setpoint = self.controller.update(dt, state.position_ned, state.yaw, est[:2], est[2:])
            except (ValueError, FloatingPointError):
                setpoint = None
        out, action = self.governor.decide(SafetyInputs(now, setpoint, pipeline_time, target_time,
                                                        state.position_ned, self.link.follow_mode_active(state),
                                                        state.last_heartbeat))
        if out is not None:
            try:
                self.link.send_velocity(out.north, out.east, out.down, out.yaw_rate)
                self.setpoint_times.append(now)
                if capture is not None and capture != self._latency_capture:
                    # frame-to-setpoint: the first setpoint computed from each new measurement
                    self._latency_capture = capture
                    self.latencies.append(now - capture)
            except (LinkError, OSError) as exc:
                self.event("send_failed", str(exc))
        self._measure(state, truth)
        self._act(action)

    def _act(self, action: str) -> None:
        if action == CONTINUE:
            return
        if action == RELEASE:
            self.end_state = "released to the operator"
            self.stop.set()
        elif action == HOLD and not self.governor.commanded_exit:
            self.governor.commanded_exit = True
            self._safe_call(self.link.hold)
        elif action == RESUME:
            self.governor.commanded_exit = False
            self._safe_call(self.link.start_follow)
        elif action in (RETURN, LAND):
            self._finish(action, "safety")
            self.stop.set()

    def _safe_call(self, call) -> None:
        try:
            call()
        except LinkError as exc:
            self.event("command_failed", str(exc))

    def _measure(self, state, truth) -> None:
        if truth is None or not hasattr(truth, "target_ned"):
            return
        target = np.asarray(truth.target_ned)
        distance = float(np.hypot(*(state.position_ned[:2] - target)))
        self.distance_errors.append(distance - self.cfg.follow.standoff_m)
        self.height_errors.append(-float(state.position_ned[2]) - self.cfg.follow.height_m)

    # -- report ------------------------------------------------------------------------------
    def report(self) -> dict:
        def stats(values: list[float]) -> dict:
            arr = np.asarray(values, dtype=float)
            if arr.size == 0:
                return {"mean": None, "rms": None, "n": 0}
            return {"mean": float(arr.mean()), "rms": float(math.sqrt((arr ** 2).mean())), "n": int(arr.size)}

        times = np.asarray(self.setpoint_times)
        rate = float((len(times) - 1) / (times[-1] - times[0])) if len(times) > 1 else 0.0
        lat = np.asarray(self.latencies) * 1e3
        t0 = self.t0
        return {
            "end_state": self.end_state,
            "phase_reached": self.phase,
            "frames": self.frames,
            "in_view_fraction": float(np.mean(self.in_view)) if self.in_view else None,
            "distance_error_m": stats(self.distance_errors),
            "height_error_m": stats(self.height_errors),
            "tracker_iou_mean": float(np.mean(self.ious)) if self.ious else None,
            "setpoint_rate_hz": rate,
            "setpoints_sent": int(len(times)),
            "setpoint_interval_ms": _interval_stats(times),
            "latency_ms": {"p50": float(np.percentile(lat, 50)) if lat.size else None,
                           "p99": float(np.percentile(lat, 99)) if lat.size else None},
            "safety_events": [{"t": round(e.t - t0, 3), "kind": e.kind, "detail": e.detail}
                              for e in self.governor.events],
            "config": {"follow": asdict(self.cfg.follow), "safety": asdict(self.cfg.safety),
                       "seconds": self.cfg.seconds, "end_action": self.cfg.end_action},
        }
