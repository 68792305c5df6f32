"""A replay's resident memory does not grow with the recording's length: `statrack replay` reads
a recording lazily (companion/recording_stream.py), one chunk at a time.

Two recordings of the same synthetic flight, 1 and 4 minutes long (camera frames at 5 fps, a
20 Hz setpoint stream, every event a real pipeline produced), are each replayed in a fresh
process; the peak RSS the replay adds must be the same for both, within a few MB. The whole-file
reader (`read_recording`) replays the same files as the control: its peak grows by about the
frames' bytes, which shows the measurement sees growth where there is some.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from companion.control import FollowConfig
from companion.filter import FilterConfig
from companion.geometry import CameraModel
from companion.pipeline import Pose, TickInputs, setpoint_to_list
from companion.recording import Recorder, RecordingConfig
from companion.recording_reader import read_recording
from companion.recording_stream import open_recording
from companion.replay import RECORDED, build_pipeline, replay
from companion.safety import SafetyConfig
from companion.topics import ACTIVATE, INIT, MEASUREMENT, TICK

pytestmark = pytest.mark.slow

FPS, TICK_HZ = 5, 20
CAMERA = CameraModel(160, 120, 80.0, -45.0)

REPLAY = textwrap.dedent("""
    import json, sys
    from companion.recording_reader import read_recording
    from companion.recording_stream import open_recording
    from companion.replay import replay
    from companion.resource_sampler import peak_rss_mb
    how, path = sys.argv[1], sys.argv[2]
    before = peak_rss_mb()  # after the imports
    recording = read_recording(path) if how == "eager" else open_recording(path)
    report = replay(recording, "recorded", progress=False, keep_rows=False).report
    print(json.dumps({"added_mb": peak_rss_mb() - before, "frames": report["frames"], "exact": report["exact"]}))
""")


def write_flight(path: Path, minutes: float, seed: int = 0) -> int:
    """A recording of `minutes` of follow as the mission writes one, from a real pipeline fed a
    target that drifts across the image; returns the bytes of its stored frames."""
    run = {"mission": {"follow": asdict(FollowConfig()), "safety": asdict(SafetyConfig()),
                       "filter": asdict(FilterConfig())}, "camera": asdict(CAMERA), "tracker": {"name": "synthetic"}}
    pipeline = build_pipeline(json.loads(json.dumps(run)))
    rng = np.random.default_rng(seed)
    images = [rng.integers(0, 256, (CAMERA.height, CAMERA.width, 3), dtype=np.uint8) for _ in range(8)]
    rec = Recorder(path, run, RecordingConfig(image_format="png", max_pending_images=1 << 30))
    pose = Pose((0.0, 0.0, -15.0), 0.0, 0.0, 0.0)
    seq, t0 = 0, 100.0

    def event(topic: str, t: float, payload: dict) -> None:
        nonlocal seq
        seq += 1
        rec.event(topic, t, {"seq": seq, **payload})

    def frame(index: int, t: float, initial: bool) -> None:
        box = (70.0 + 10.0 * np.sin(t / 7.0), 50.0 + 5.0 * np.cos(t / 5.0), 16.0, 12.0)
        rec.frame(index, t, images[index % len(images)], force=initial)
        rec.truth(index, t, SimpleNamespace(box=box, visibility=1.0, in_view=True, target_ned=(15.0, 0.0, 0.0)))
        if initial:
            event(INIT, t, {"frame_index": index, "capture_time": t, "box": list(box), "origin": "simulator",
                            "retarget": False})
        pipeline.measure(t, box, 0.9, pose, found=True)
        event(MEASUREMENT, t, {"frame_index": index, "capture_time": t, "box": list(box), "score": 0.9,
                               "valid": True, "found": True, "initial": initial, "pose": pose.to_dict()})

    frame(0, t0, initial=True)
    pipeline.activate([0.0, 0.0, 0.0])
    event(ACTIVATE, t0, {"velocity_ned": [0.0, 0.0, 0.0]})
    index = 1
    for k in range(1, int(minutes * 60 * TICK_HZ) + 1):
        now = t0 + k / TICK_HZ
        if k % (TICK_HZ // FPS) == 0:
            frame(index, now, initial=False)
            index += 1
        inputs = TickInputs(now=now, dt=1.0 / TICK_HZ, position_ned=(0.0, 0.0, -15.0), yaw=0.0,
                            follow_mode_active=True, last_heartbeat=now)
        out = pipeline.tick(inputs)
        event(TICK, now, {**inputs.to_dict(), "setpoint": setpoint_to_list(out.setpoint), "action": out.action,
                          "command": out.command, "target_estimate": out.target_estimate})
    stats = rec.close({"end_state": "hold"})
    assert stats["error"] is None and stats["images"] == index
    return sum(len(stored[1]) for stored in read_recording(path).images.values())


def _replay_in_a_process(how: str, path: Path) -> dict:
    proc = subprocess.run([sys.executable, "-c", REPLAY, how, str(path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    root = tmp_path_factory.mktemp("replay_memory")
    return {minutes: (root / f"{minutes}min.mcap", write_flight(root / f"{minutes}min.mcap", minutes))
            for minutes in (1, 4)}


def test_the_streamed_replay_equals_the_whole_file_replay(flights):
    path, _ = flights[1]
    streamed = replay(open_recording(path), RECORDED, progress=False)
    whole = replay(read_recording(path), RECORDED, progress=False)
    assert streamed.report == {**whole.report}
    assert streamed.report["exact"] and streamed.report["frames"] == 1 + 60 * FPS
    assert streamed.frames == whole.frames and streamed.ticks == whole.ticks
    lean = replay(open_recording(path), RECORDED, progress=False, keep_rows=False)
    assert lean.report == whole.report and not lean.frames and not lean.ticks


def test_resident_memory_does_not_grow_with_the_recording(flights):
    (_, short_bytes), (_, long_bytes) = flights[1], flights[4]
    more_frames_mb = (long_bytes - short_bytes) / 2**20
    assert more_frames_mb > 40  # the long flight stores this much more
    streamed = {m: _replay_in_a_process("stream", path) for m, (path, _) in flights.items()}
    whole = {m: _replay_in_a_process("eager", path) for m, (path, _) in flights.items()}
    for runs in (streamed, whole):
        assert runs[1]["exact"] and runs[4]["exact"] and runs[4]["frames"] == 1 + 4 * 60 * FPS
    # the control: the whole-file reader keeps every frame, and the measurement shows it
    assert whole[4]["added_mb"] - whole[1]["added_mb"] > 0.5 * more_frames_mb, whole
    # the stream holds a chunk; four times the flight adds a few arrays of per-tick numbers at most
    assert streamed[4]["added_mb"] - streamed[1]["added_mb"] < 8.0, streamed
    assert streamed[4]["added_mb"] < 0.25 * whole[4]["added_mb"], (streamed, whole)
