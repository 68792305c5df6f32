"""Replay a recorded flight through the same pipeline: recorded inputs in, setpoints compared.

Three ways to get each frame's box:
- `recorded`: the tracker outputs stored in the recording. Same code, same inputs in the same
  order, so the setpoints must equal the recorded ones exactly (max difference 0.0).
- `truth`: the simulator's true box (what `--tracker truth` flew with).
- a tracker (spiking or OpenCV): run again on the recorded frames. With the flight's own
  checkpoint and lossless (png) frames the setpoints agree to float tolerance; with another
  tracker or config the report shows what changed: IoU against truth, setpoint differences.

The vehicle side is open loop: vehicle states and tick times are the recorded ones, so a
replay answers "what would this tracker have commanded here", not "where would it have flown".

The recording may be read whole (`recording_reader.Recording`) or lazily
(`recording_stream.RecordingStream`, what `statrack replay` uses): the replay reads it one event
at a time either way, and keeps the per-frame and per-tick rows only when asked (`keep_rows`,
for the overlay video and the flight plot), so a replay without them holds no more for an
hour's flight than for a minute's.
"""

from __future__ import annotations

import logging
from array import array
from dataclasses import dataclass, field
from typing import Any, Union

import numpy as np
from tqdm import tqdm

from tracker.base import SearchGuidedTracker, iou

from . import topics
from .control import FollowConfig
from .filter import FilterConfig
from .geometry import CameraModel
from .pipeline import FollowPipeline, Pose, TickInputs, setpoint_to_list
from .recording import RecordingError
from .recording_reader import Recording
from .recording_stream import RecordingStream, decode_image
from .safety import SafetyConfig
from .truth_score import TruthScore, truth_from_record
from .truth_tracker import TruthTracker

log = logging.getLogger(__name__)

RECORDED, TRUTH = "recorded", "truth"

AnyRecording = Union[Recording, RecordingStream]


@dataclass
class FrameRow:
    """One processed frame as the replay saw it (for the overlay video and plots)."""

    frame_index: int
    t: float
    box: tuple | None  # the replayed tracker's box (None: nothing usable)
    score: float
    filter_box: tuple | None
    truth_box: tuple | None
    recorded_box: tuple | None
    found: bool = True  # False: the tracker kept its box without seeing the target
    has_image: bool = True  # the recording stores this frame's image (the overlay video draws it)


@dataclass
class TickRow:
    t: float
    position_ned: tuple
    setpoint: list | None
    recorded_setpoint: list | None
    target_estimate: tuple | None
    action: str


@dataclass
class ReplayResult:
    report: dict
    frames: list[FrameRow] = field(default_factory=list)  # empty unless the replay kept its rows
    ticks: list[TickRow] = field(default_factory=list)
    score: TruthScore | None = None  # the replayed boxes and ticks against the recorded truth


def build_pipeline(config: dict) -> FollowPipeline:
    try:
        mission, camera = config["mission"], config["camera"]
        # runs recorded before these settings existed flew unguided, re-seeded on one far point,
        # extrapolated the box's size and kept the ground estimate through an operator's retarget
        filter_cfg = {"guide_tracker": False, "reacquire_sightings": 1, "box_size_model": "velocity",
                      "retarget_reseeds_ground": False, **mission["filter"]}
        return FollowPipeline(CameraModel(**camera), FollowConfig(**mission["follow"]),
                              SafetyConfig(**mission["safety"]), FilterConfig(**filter_cfg))
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(f"the recording's run config cannot rebuild the pipeline: {exc}") from None


def replay(recording: AnyRecording, tracker: Any = RECORDED, progress: bool = True,
           keep_rows: bool = True) -> ReplayResult:
    """Run the recording's pipeline events again. `tracker`: RECORDED, TRUTH or a Tracker object.
    `keep_rows`: keep a FrameRow per frame and a TickRow per tick (what the overlay video and the
    flight plot draw; a long flight's rows take memory, the report needs none of them)."""
    if isinstance(recording, Recording) and not recording.events:  # a stream can tell only at its end
        raise _no_events(recording)
    mode = tracker if isinstance(tracker, str) else "rerun"
    if mode not in (RECORDED, TRUTH, "rerun"):
        raise RecordingError(f"unknown replay tracker {tracker!r}")
    if mode == "rerun" and not recording.stores_images:
        raise _no_images(recording)
    pipeline = build_pipeline(recording.config)
    result = ReplayResult({})
    diffs = array("d")
    mismatches = commands_differ = missing = frames = ticks = events = 0
    recorded_ious = array("d")
    tracker_ready = False
    truth_tracker = TruthTracker()
    follow = recording.config.get("mission", {}).get("follow", {})
    # the flight's own scoring, fed the recorded truth in the recorded order
    result.score = scoring = TruthScore(follow.get("standoff_m", 0.0), follow.get("height_m", 0.0))
    guidable = isinstance(tracker, SearchGuidedTracker)  # as the mission decides it
    total = len(recording.events) if isinstance(recording, Recording) else None
    for step in tqdm(recording.steps(), total=total, desc="replay", unit="event", disable=not progress,
                     dynamic_ncols=True):
        ev = step.event
        topic = ev["topic"]
        events += 1
        if topic == topics.INIT:
            if ev.get("retarget"):
                pipeline.retarget()
            if mode == "rerun":
                image = decode_image(step.image, recording.path, int(ev["frame_index"]))
                if image is None:
                    raise RecordingError(f"{recording.path}: the frame the tracker was initialised on "
                                         f"({ev['frame_index']}) is not stored; cannot rerun a tracker")
                tracker.init(image, tuple(ev["box"]))
                tracker_ready = True
        elif topic == topics.ACTIVATE:
            pipeline.activate(ev["velocity_ned"])
        elif topic == topics.MEASUREMENT:
            index = int(ev["frame_index"])
            truth = truth_from_record(step.truth)
            truth_box = truth.box if truth is not None else None
            recorded_box = tuple(ev["box"]) if ev["box"] is not None else None
            # recordings from before `found` existed fused every valid box as a sighting
            raw, score, valid, found = recorded_box, float(ev["score"]), bool(ev["valid"]), bool(ev.get("found", True))
            if not ev["initial"]:
                if mode == TRUTH:  # the same rule as the flight's --tracker truth
                    out = truth_tracker.from_truth(truth)
                    raw, score, valid, found = out.box, out.score, out.valid, out.found
                elif mode == "rerun":
                    image = decode_image(step.image, recording.path, index)
                    if image is None or not tracker_ready:
                        missing += 1
                        raw, score, valid, found = None, 0.0, False, False
                    else:
                        hint = pipeline.search_box(float(ev["capture_time"])) if guidable else None
                        out = tracker.update(image) if hint is None else tracker.update_near(image, hint)
                        raw, score, valid, found = (tuple(float(v) for v in out.box), float(out.score),
                                                    bool(out.valid), bool(out.found))
                if truth_box is not None and recorded_box is not None:
                    recorded_ious.append(iou(recorded_box, truth_box))
            elif mode == TRUTH:
                truth_tracker.init(None, tuple(ev["box"]))
            scoring.frame(truth, raw, initial=bool(ev["initial"]))
            box = raw if valid else None
            pipeline.measure(float(ev["capture_time"]), box, score, Pose.from_dict(ev["pose"]), found=found)
            frames += 1
            if keep_rows:
                bf = pipeline.box_filter
                result.frames.append(FrameRow(index, float(ev["capture_time"]), box, score,
                                              bf.box_at(float(ev["capture_time"])) if bf.last_update is not None
                                              else None, truth_box, recorded_box, found, step.image is not None))
        elif topic == topics.TICK:
            inputs = TickInputs.from_dict(ev)
            out = pipeline.tick(inputs)
            mine, theirs = setpoint_to_list(out.setpoint), ev["setpoint"]
            if (mine is None) != (theirs is None):
                mismatches += 1
            elif mine is not None:
                diffs.append(max(abs(a - b) for a, b in zip(mine, theirs)))
            if out.command != ev["command"]:
                commands_differ += 1
            scoring.tick(inputs.now, inputs.position_ned)
            ticks += 1
            if keep_rows:
                result.ticks.append(TickRow(inputs.now, inputs.position_ned, mine, theirs, out.target_estimate,
                                            out.action))
    if not events:
        raise _no_events(recording)
    if missing:
        log.warning("%d frames had no stored image: the rerun tracker skipped them", missing)
    result.report = _report(recording, mode, tracker, result, frames, ticks, diffs, mismatches, commands_differ,
                            missing, recorded_ious)
    return result


def _no_events(recording: AnyRecording) -> RecordingError:
    return RecordingError(f"{recording.path} holds no pipeline events to replay (did the run reach acquisition?)")


def _no_images(recording: AnyRecording) -> RecordingError:
    return RecordingError(f"{recording.path} stores no camera frames (recorded with images off): "
                          "only --tracker recorded or truth can replay it")


def _report(recording: AnyRecording, mode: str, tracker: Any, result: ReplayResult, frames: int, ticks: int,
            diffs: array, mismatches: int, commands_differ: int, missing: int, recorded_ious: array) -> dict:
    return {
        "recording": str(recording.path),
        "complete": recording.complete,
        "truncated": recording.truncated,
        "mode": mode,
        "tracker": getattr(tracker, "name", mode) if mode == "rerun" else mode,
        "recorded_tracker": recording.config.get("tracker", {}).get("name"),
        "frames": frames,
        "ticks": ticks,
        "frames_without_image": missing,
        "setpoints_compared": len(diffs),
        "setpoint_max_abs_diff": float(max(diffs)) if diffs else 0.0,
        "setpoint_mean_abs_diff": float(np.mean(diffs)) if diffs else 0.0,
        "setpoint_sent_mismatches": mismatches,
        "commands_differ": commands_differ,
        "exact": mismatches == 0 and commands_differ == 0 and (max(diffs) if diffs else 0.0) == 0.0,
        **result.score.report(),  # in view, tracker IoU, distance and height errors, as the flight scored them
        "recorded_tracker_iou_mean": float(np.mean(recorded_ious)) if recorded_ious else None,
        "safety_events": len(recording.safety),
    }


def distance_errors(recording: AnyRecording, result: ReplayResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, horizontal distance - standoff, height error) per tick with truth, as the flight scored them."""
    score = result.score
    if score is None:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    return np.array(score.tick_times), np.array(score.distance_errors), np.array(score.height_errors)
