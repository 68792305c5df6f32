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
from array import array
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol, Sequence

import numpy as np

from tracker.base import SearchGuidedTracker

from .clock import LockstepClock, LockstepError, MonotonicClock
from .control import FollowConfig
from .filter import FilterConfig
from .geometry import CameraModel
from .pipeline import (CMD_HOLD, CMD_LAND, CMD_RELEASE, CMD_RESUME, CMD_RETURN, FollowPipeline, Pose, TickInputs,
                       setpoint_to_list)
from .safety import HOLD, LAND, RETURN, SafetyConfig, SafetyEvent
from .sources import Frame, FrameSource, source_ended
from .topics import ACTIVATE, INIT, MEASUREMENT, TICK
from .vehicle.base import LinkError, OperatorTakeover, VehicleLink, check_not_taken_over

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


class FlightObserver(Protocol):
    """Watches a flight without taking part in it (scoring against a simulator's truth:
    `companion.truth_score.TruthScore`). Called under the mission's lock, in the order the
    pipeline saw each frame and tick."""

    def frame(self, truth: Any, box: Sequence[float] | None, initial: bool = False) -> None: ...

    def tick(self, t: float, position_ned: Sequence[float]) -> None: ...

    def report(self) -> dict: ...


class SourceEnded(LinkError):
    """The frame source (a file, a folder) ended before there was anything to follow."""


class Mission:
    """Runs the phases and the two loops; the pipeline holds all filter and control state.

    `recorder` (a `companion.recording.Recorder`, optional) receives every frame, truth, tracker
    result and pipeline input/output; the pipeline calls and their recording happen under one
    lock, so the recorded order is the order in which they were applied. `observer` (optional)
    sees the same frames and ticks and adds its measurements to the report.

    A tracker answers from the image (`update`, or `update_near` with the box filter's search
    region); one that needs the whole frame (the simulator's truth as tracker) has `update_frame`.
    """

    def __init__(self, link: VehicleLink, source: FrameSource, tracker, camera: CameraModel,
                 cfg: MissionConfig | None = None, gcs=None, recorder=None,
                 clock: MonotonicClock | LockstepClock | None = None,
                 observer: FlightObserver | None = None) -> None:
        self.link, self.source, self.tracker, self.camera = link, source, tracker, camera
        # the one clock every phase, loop, timestamp and wait of the mission reads (the link's)
        self.clock = clock or getattr(link, "clock", None) or MonotonicClock()
        self._guidable = isinstance(tracker, SearchGuidedTracker)  # the box filter may set its search region
        self.gcs = gcs  # GroundStationInterface: camera-tracking commands and status
        self.recorder = recorder
        self.observer = observer
        self.cfg = cfg or MissionConfig()
        self.pipeline = FollowPipeline(camera, self.cfg.follow, self.cfg.safety, self.cfg.filter)
        self.lock = threading.Lock()  # pipeline state + recording order
        self._seq = 0
        self._events_recorded = 0
        self._size_reported = False
        self._took_off_at: float | None = None  # when the companion's takeoff reached its height
        if gcs is not None:
            gcs.accepting_targets = False  # no rectangle before the climb is over (see _run)
        self._last_image = None
        self._freeze_reported = False
        self._status: dict = {}  # the newest score, setpoint and safety action, for a status display
        self.stop = threading.Event()
        self.end_state = "not started"
        self.t0 = self.clock.now()
        # measurements for the report
        self.frames = 0
        self.frames_not_found = 0  # the tracker kept its box without seeing the target
        self.gimbal_frames = 0  # frames whose geometry used the gimbal's reported attitude
        # machine floats, not lists of Python floats: one per tick for the whole flight (an hour: 72,000)
        self.latencies = array("d")
        self.setpoint_times = array("d")
        self._latency_capture: float | None = None
        self._last_measured_capture: float | None = None
        self.phase = "connect"

    @property
    def governor(self):
        return self.pipeline.governor

    def t(self) -> float:
        return self.clock.now() - self.t0

    def event(self, kind: str, detail: str) -> None:
        with self.lock:
            self.governor.events.append(SafetyEvent(self.clock.now(), kind, detail))
            self._record_new_events()
        log.info("%s: %s", kind, detail)

    # -- recording (always under self.lock) ----------------------------------------------------
    def _record(self, topic: str, t: float, payload: dict) -> None:
        self._seq += 1
        if self.recorder is not None:
            self.recorder.event(topic, t, {"seq": self._seq, **payload})

    def _record_new_events(self) -> None:
        events = self.governor.events
        if self.recorder is not None:
            for e in events[self._events_recorded:]:
                self.recorder.safety_event(e.t, e.kind, e.detail)
        self._events_recorded = len(events)

    def _record_frame(self, frame: Frame, force: bool = False) -> None:
        if self.recorder is None:
            return
        self.recorder.frame(frame.index, frame.capture_time, frame.image, force=force)
        if frame.truth is not None:
            self.recorder.truth(frame.index, frame.capture_time, frame.truth)

    # -- phases ------------------------------------------------------------------------------
    def run(self) -> dict:
        with self.clock.participant():  # in lockstep, simulated time moves only while this thread waits
            return self._run()

    def _run(self) -> dict:
        try:
            self.phase = "connect"
            self.link.connect()
            self.phase = "ready"
            self.link.wait_ready(self.cfg.ready_timeout_s)
            if self.cfg.takeoff:
                self.phase = "takeoff"
                self.link.arm_and_takeoff(self.cfg.follow.height_m)
                self._took_off_at = self.clock.now()
            self.phase = "acquire"
            if self.gcs is not None:
                self.gcs.accepting_targets = True  # from now on a rectangle refers to the image being flown
            first = self._acquire(timeout=15.0)
            self.phase = "follow"
            velocity = [float(v) for v in self.link.snapshot().velocity_ned]
            with self.lock:
                self.pipeline.activate(velocity)
                self._record(ACTIVATE, self.clock.now(), {"velocity_ned": velocity})
            self.link.start_follow()
            self._fresh_measurement(timeout=1.0)
            self._follow(first)
        except OperatorTakeover as exc:  # before the follow: theirs, and nothing more is sent or commanded
            with self.lock:
                self.governor.operator_took_over(self.clock.now(), f"in {self.phase}: {exc}")
                self._record_new_events()
            log.warning("%s during %s: control released for good", exc, self.phase)
            self.end_state = "released to the operator"
        except (LinkError, LockstepError) as exc:
            self.event("link_error", str(exc))
            self.end_state = f"failed in {self.phase}: {exc}"
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM (the CLI raises it): hold, then let it end the program
            self.event("interrupted", f"interrupted in {self.phase}")
            self.stop.set()
            if self.phase in ("follow", "acquire", "takeoff"):
                self._finish(HOLD, "interrupted")
            self.end_state = f"interrupted in {self.phase} (Hold)"
            raise
        except Exception as exc:  # a bug or bad input must not leave the vehicle in the follow mode
            log.exception("mission failed in %s", self.phase)
            self.event("internal_error", f"{type(exc).__name__}: {exc}")
            self.stop.set()
            if self.phase in ("follow", "acquire", "takeoff"):
                self._finish(HOLD, "internal error")
            self.end_state = f"failed in {self.phase}: {type(exc).__name__}: {exc}"
        finally:
            self.stop.set()
        return self.report()

    def _acquire(self, timeout: float) -> Frame:
        end = self.clock.now() + timeout
        while self.clock.now() < end:
            if self._took_off_at is not None:  # hovering where the takeoff left it: a pilot may take over
                check_not_taken_over(self.link, self._took_off_at)
            frame = self.source.read()
            if frame is None:
                if source_ended(self.source):
                    raise SourceEnded("the video source ended before the target was acquired")
                self.clock.sleep(0.01)
                continue
            requested = self.gcs.take_requested_box() if self.gcs is not None else None
            origin = "ground station" if requested else "config" if self.cfg.initial_box else "simulator"
            box = requested or self.cfg.initial_box or (frame.truth.box if frame.truth is not None else None)
            if box is None:
                continue
            self._record_frame(frame, force=True)  # a replay must be able to initialise its tracker here
            self.tracker.init(frame.image, box)
            self._initialise(frame, box, origin, retarget=False)
            log.info("target acquired at %s", [round(v, 1) for v in box])
            return frame
        raise LinkError("no target to acquire: give --box, or use a simulated source that announces the target")

    def _frozen(self, frame: Frame) -> bool:
        """A camera that hands over the same buffer again (a frozen driver or stream) is giving no
        new frame: its repeats must not count as sightings of a target that stands still in the
        image while the vehicle moves. Real sensors never give two identical frames (noise)."""
        last, self._last_image = self._last_image, frame.image
        if frame.image is None or last is None or last.shape != frame.image.shape:
            self._freeze_reported = False
            return False
        if not (np.array_equal(last[::16, ::16], frame.image[::16, ::16]) and np.array_equal(last, frame.image)):
            self._freeze_reported = False
            return False
        if not self._freeze_reported:
            self._freeze_reported = True
            self.event("camera_frozen", "the camera repeats its last frame: repeats are skipped")
        return True

    def _fresh_measurement(self, timeout: float) -> None:
        """Track the newest frame before the setpoint stream starts: entering the follow mode takes
        the autopilot a while (PX4 wants setpoints streaming before OFFBOARD, then the heartbeat must
        show it), and the measurement from acquisition is then older than the setpoints' time to
        live. Without a fresh one the follow would begin with a stale-setpoint stop."""
        end = self.clock.now() + timeout
        while self.clock.now() < end:
            frame = self.source.read()
            if frame is not None:
                self._process(frame)
                return
            if source_ended(self.source):
                return
            self.clock.sleep(0.002)

    def _initialise(self, frame: Frame, box, origin: str, retarget: bool) -> None:
        """The tracker was (re)initialised on `frame`: the box itself is the first measurement."""
        box = tuple(float(v) for v in box)
        pose = self._pose_at(frame.capture_time)
        with self.lock:
            if retarget:
                self.pipeline.retarget()
            self._record(INIT, frame.capture_time, {"frame_index": frame.index, "capture_time": frame.capture_time,
                                                    "box": list(box), "origin": origin, "retarget": retarget})
            self._apply_measurement(frame, box, 1.0, True, pose, initial=True)
            if self.observer is not None:
                self.observer.frame(frame.truth, box, initial=True)

    def _follow(self, first: Frame) -> None:
        streamer = self.clock.start_thread(self._setpoint_loop, name="setpoints")
        deadline = self.clock.now() + self.cfg.seconds
        why = "mission time elapsed"
        try:
            while self.clock.now() < deadline and not self.stop.is_set():
                frame = self.source.read()
                if frame is None:
                    if source_ended(self.source):  # an event, not a lost target: the follow is over
                        why = "the video source ended"
                        self.event("source_ended", "the video source delivered its last frame")
                        break
                    self.clock.sleep(0.002)
                    continue
                if self.gcs is not None and self._ground_station(frame):
                    break
                self._process(frame)
        finally:
            self.stop.set()
            # wait for a link command the setpoint thread may be in (a mode change takes seconds), so
            # the end action below is the last command the vehicle gets
            self.clock.join(streamer, timeout=30.0)
        if self.end_state == "not started":
            self._finish(self.cfg.end_action, why)

    def _ground_station(self, frame: Frame) -> bool:
        """Obey the ground station: a new rectangle re-initialises the tracker; stop ends following."""
        if self.gcs.stop_requested:
            self.stop.set()
            self._finish(HOLD, "the ground station stopped tracking")
            self.end_state = "stopped by ground station"
            return True
        box = self.gcs.take_requested_box()
        if box is not None:
            self._record_frame(frame, force=True)
            self.tracker.init(frame.image, box)
            self._initialise(frame, box, "ground station", retarget=True)
            self.event("retarget", f"ground station selected {[round(v) for v in box]}")
        bf = self.pipeline.box_filter
        recent = bf.last_update is not None and frame.capture_time - bf.last_update < 0.5
        self.gcs.stream_status(bf.box_at(frame.capture_time) if recent else None)
        return False

    def _finish(self, action: str, why: str) -> None:
        try:
            if action == RETURN:
                self.link.return_home()
            elif action == LAND:
                self.link.land()
            elif action == HOLD:
                self.link.hold()
        except (LinkError, LockstepError) as exc:
            self.event("end_action_failed", f"{action}: {exc}")
        self.end_state = {"hold": "hold", "return": "returning", "land": "landing"}.get(action, action)
        log.info("mission end: %s (%s)", self.end_state, why)

    # -- vision ------------------------------------------------------------------------------
    def _pose_at(self, t: float) -> Pose:
        # the vehicle's attitude and position when the frame was captured, not the newest ones, and
        # the gimbal's then where the link reads one (None: the camera model's fixed mount)
        state = self.link.state_at(t) if hasattr(self.link, "state_at") else self.link.snapshot()
        gimbal = self.link.gimbal_at(t) if hasattr(self.link, "gimbal_at") else None
        return Pose.of(state, gimbal)

    def _process(self, frame: Frame) -> None:
        if frame.image is not None and frame.image.shape[:2] != (self.camera.height, self.camera.width):
            # a camera that changed its resolution: its boxes would be put in the wrong place on the ground
            if not self._size_reported:
                self._size_reported = True
                self.event("frame_size", f"{frame.image.shape[1]}x{frame.image.shape[0]} frames from a "
                                         f"{self.camera.width}x{self.camera.height} camera model: frames skipped")
            return
        if self._frozen(frame):
            return
        self._record_frame(frame)
        hint = None
        if hasattr(self.tracker, "update_frame"):
            result = self.tracker.update_frame(frame)
        else:
            with self.lock:
                hint = self.pipeline.search_box(frame.capture_time) if self._guidable else None
            result = self.tracker.update(frame.image) if hint is None else self.tracker.update_near(frame.image, hint)
        self.clock.charge(frame.capture_time)  # lockstep: the result is ready a fixed latency after capture
        raw_box, valid, found, score = result.box, bool(result.valid), bool(result.found), float(result.score)
        self.frames += 1
        self.frames_not_found += not found
        pose = self._pose_at(frame.capture_time)
        self.gimbal_frames += pose.gimbal is not None
        with self.lock:
            self._apply_measurement(frame, raw_box, score, valid, pose, initial=False, search_box=hint, found=found)
            if self.observer is not None:
                self.observer.frame(frame.truth, raw_box)

    def _apply_measurement(self, frame: Frame, raw_box, score: float, valid: bool, pose: Pose,
                           initial: bool, search_box=None, found: bool = True) -> None:
        """Feed one frame's result to the pipeline and record inputs and outcome (caller holds the lock)."""
        box = tuple(float(v) for v in raw_box) if raw_box is not None else None
        outcome = self.pipeline.measure(frame.capture_time, box if valid else None, float(score), pose, found=found)
        self._status["score"] = float(score) if not initial else None
        if outcome.ground_accepted:
            self._last_measured_capture = frame.capture_time
        if self.recorder is None:  # the payload below is only for the recording
            return
        bf = self.pipeline.box_filter
        filter_box = list(bf.box_at(frame.capture_time)) if bf.last_update is not None else None
        self._record(MEASUREMENT, frame.capture_time, {
            "frame_index": frame.index, "capture_time": frame.capture_time, "box": list(box) if box else None,
            "score": float(score), "valid": bool(valid), "found": bool(found), "initial": initial,
            "pose": pose.to_dict(),
            "accepted": outcome.accepted, "ground_point": outcome.ground_point, "filter_box": filter_box,
            "search_box": list(search_box) if search_box is not None else None})
        self.recorder.annotations(frame.capture_time, box if valid else None, filter_box,
                                  frame.truth.box if frame.truth is not None else None)

    # -- setpoints ---------------------------------------------------------------------------
    def _setpoint_loop(self) -> None:
        period = 1.0 / self.cfg.setpoint_hz
        next_tick = self.clock.now()
        last = next_tick
        while not self.stop.is_set():
            now = self.clock.now()
            if now < next_tick - 1e-6:  # a microsecond's slack: simulated time is whole milliseconds
                self.clock.sleep_until(next_tick)
                continue
            next_tick += period
            if next_tick < now:  # after a stall: no catch-up burst
                next_tick = now + period
            dt, last = now - last, now
            try:
                self._tick(now, dt)
            except Exception as exc:  # stop streaming and let the mission end (Hold), never crash silently
                log.exception("setpoint tick failed")
                self.event("internal_error", f"setpoint tick: {type(exc).__name__}: {exc}")
                self.end_state = f"failed in follow: {type(exc).__name__}: {exc}"
                self.stop.set()
                self._finish(HOLD, "internal error in the setpoint loop")
                return

    def _tick(self, now: float, dt: float) -> None:
        state = self.link.snapshot()
        inputs = TickInputs(now, dt, tuple(float(v) for v in state.position_ned), float(state.yaw),
                            bool(self.link.follow_mode_active(state)),
                            state.last_heard if state.last_heartbeat is not None else None, state.last_heartbeat,
                            bool(self.link.companion_mode_active(state)), state.battery_pct)
        with self.lock:
            outcome = self.pipeline.tick(inputs)
            capture = self._last_measured_capture
            estimate = outcome.target_estimate
            self._status.update(
                setpoint=setpoint_to_list(outcome.setpoint), action=outcome.action,
                distance_m=None if estimate is None else
                float(math.hypot(estimate[0] - state.position_ned[0], estimate[1] - state.position_ned[1])))
            self._record(TICK, now, {**inputs.to_dict(), "setpoint": setpoint_to_list(outcome.setpoint),
                                     "action": outcome.action, "command": outcome.command,
                                     "target_estimate": outcome.target_estimate,
                                     "velocity_ned": [float(v) for v in state.velocity_ned]})
            self._record_new_events()
            if self.observer is not None:
                self.observer.tick(now, state.position_ned)
        out = outcome.setpoint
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
        self._act(outcome.command)

    def _act(self, command: str | None) -> None:
        if command is None:
            return
        if command == CMD_RELEASE:
            self.end_state = "released to the operator"
            self.stop.set()
        elif command == CMD_HOLD:
            self._safe_call(self.link.hold)
        elif command == CMD_RESUME:
            self._safe_call(self.link.start_follow)
        elif command in (CMD_RETURN, CMD_LAND):
            self._finish(command, "safety")
            self.stop.set()

    def _safe_call(self, call) -> None:
        try:
            call()
        except (LinkError, LockstepError) as exc:
            self.event("command_failed", str(exc))

    def status(self) -> dict:
        """What a status line shows now: phase, frames so far, the newest tracker score, the
        distance to the target estimate, the newest setpoint and the safety governor's action."""
        with self.lock:
            return {"phase": self.phase, "t": self.t(), "frames": self.frames, **self._status}

    # -- report ------------------------------------------------------------------------------
    def report(self) -> dict:
        """What the flight did; the observer's measurements (truth-based) where there is one."""
        times = np.asarray(self.setpoint_times)
        rate = float((len(times) - 1) / (times[-1] - times[0])) if len(times) > 1 else 0.0
        lat = np.asarray(self.latencies) * 1e3
        t0 = self.t0
        scored = self.observer.report() if self.observer is not None else {}
        return {
            "end_state": self.end_state,
            "phase_reached": self.phase,
            "frames": self.frames,
            "frames_not_found": self.frames_not_found,
            "gimbal_frames": self.gimbal_frames,
            **scored,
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
