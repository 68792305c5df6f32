"""The MCAP recording file itself: round trip, crash safety, bad files (no simulator needed)."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.writer import Writer

from companion.cli import main
from companion.recording import Recorder, RecordingConfig, RecordingError
from companion.recording_reader import read_recording
from companion.recording_stream import open_recording
from companion.topics import MEASUREMENT, TICK

RUN = {"mission": {}, "camera": {}, "tracker": {"name": "test"}}


def _image(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(48, 64, 3), dtype=np.uint8)


def test_round_trip_keeps_values_bit_for_bit(tmp_path):
    path = tmp_path / "run.mcap"
    rec = Recorder(path, RUN, RecordingConfig(image_format="png"))
    t0 = time.monotonic()
    values = [0.1 + 1e-17 * k for k in range(5)] + [1 / 3, float("nan")]
    for k in range(20):
        rec.frame(k, t0 + 0.05 * k, _image(k))
        rec.truth(k, t0 + 0.05 * k, SimpleNamespace(box=(1.5, 2.25, 10.0, 12.0), visibility=0.9, in_view=True,
                                                       target_ned=(3.0, 4.0)))
        rec.event(TICK, t0 + 0.05 * k, {"seq": k, "now": t0 + 0.05 * k, "values": values,
                                                     "array": np.arange(3.0) / 7})
    rec.safety_event(t0 + 0.3, "stale", "no vision result")
    stats = rec.close({"end_state": "hold"})
    assert stats["images"] == 20 and stats["error"] is None
    back = read_recording(path)
    assert back.complete and back.truncated is None
    assert back.config["tracker"]["name"] == "test"
    ticks = back.of(TICK)
    assert [e["seq"] for e in ticks] == list(range(20))
    assert ticks[3]["now"] == t0 + 0.15  # floats survive JSON exactly
    assert ticks[0]["values"][:6] == values[:6] and np.isnan(ticks[0]["values"][6])
    assert ticks[0]["array"] == (np.arange(3.0) / 7).tolist()
    assert np.array_equal(back.image(7), _image(7))  # png is lossless
    assert back.truth[5]["box"] == [1.5, 2.25, 10.0, 12.0]
    assert back.safety[0]["kind"] == "stale" and abs(back.safety[0]["t"] - (t0 + 0.3)) < 1e-6
    assert back.summary["summary"] == {"end_state": "hold"}


def test_on_a_simulated_clock_no_frame_is_dropped_for_a_slow_writer(tmp_path):
    """In lockstep a frame waits for room in the backlog (no wall time reaches the flight there);
    on the wall clock a backlog of one drops most frames of a burst (never block the flight)."""
    frames = [np.random.default_rng(s).integers(0, 256, size=(480, 640, 3), dtype=np.uint8) for s in range(3)]
    simulated = SimpleNamespace(simulated=True, now=lambda: 0.0)
    counts = {}
    for name, clock in (("wall", None), ("simulated", simulated)):
        rec = Recorder(tmp_path / f"{name}.mcap", RUN, RecordingConfig(image_format="png", max_pending_images=1),
                       clock=clock)
        for i in range(60):  # a PNG of 640x480 noise takes milliseconds; enqueueing takes microseconds
            rec.frame(i, i / 20.0, frames[i % 3])
        stats = rec.close()
        counts[name] = (stats["images"], stats["images_dropped"])
    assert counts["simulated"] == (60, 0), counts
    assert counts["wall"][1] > 0 and sum(counts["wall"]) == 60, counts
    assert len(read_recording(tmp_path / "simulated.mcap").images) == 60


def test_jpeg_frames_are_smaller_and_close(tmp_path):
    import cv2

    img = cv2.GaussianBlur(np.random.default_rng(1).integers(0, 256, (96, 128, 3), dtype=np.uint8), (7, 7), 2.0)
    sizes = {}
    for fmt in ("png", "jpeg"):
        rec = Recorder(tmp_path / f"{fmt}.mcap", RUN, RecordingConfig(image_format=fmt, jpeg_quality=90))
        rec.frame(0, time.monotonic(), img)
        rec.close()
        back = read_recording(tmp_path / f"{fmt}.mcap")
        sizes[fmt] = len(back.images[0][1])
        assert np.abs(back.image(0).astype(int) - img).mean() < 4.0
    assert sizes["jpeg"] < sizes["png"]


def test_frame_rate_limit_stores_fewer_frames(tmp_path):
    rec = Recorder(tmp_path / "r.mcap", RUN, RecordingConfig(image_fps=5.0))
    t0 = time.monotonic()
    for k in range(40):  # 2 s at 20 fps
        rec.frame(k, t0 + 0.05 * k, _image(k))
    rec.close()
    assert sorted(read_recording(tmp_path / "r.mcap").images) == list(range(0, 40, 4))


WRITER = textwrap.dedent("""
    import sys, time
    from companion.recording import Recorder, RecordingConfig
    from companion.topics import TICK
    rec = Recorder(sys.argv[1], {"mission": {}, "camera": {}}, RecordingConfig(flush_s=0.2))
    k = 0
    while True:
        rec.event(TICK, time.monotonic(), {"seq": k, "payload": "x" * 200})
        k += 1
        if k == 50:
            print("ready", flush=True)
        time.sleep(0.005)
""")


def test_a_killed_run_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    deadline = time.monotonic() + 60.0
    while True:  # until the file on disk holds more than the first 50 events (flushed every 0.2 s)
        try:
            if len(read_recording(path).of(TICK)) > 50:
                break
        except RecordingError:
            pass  # not even a first chunk yet
        assert time.monotonic() < deadline, "the writer flushed nothing"
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    back = read_recording(path)
    assert not back.complete  # no summary, no footer
    seqs = [e["seq"] for e in back.of(TICK)]
    assert len(seqs) > 50 and seqs == list(range(len(seqs)))  # a gap-free prefix


def _many_chunks(path, chunk_bytes: int, count: int) -> bytes:
    rec = Recorder(path, RUN, RecordingConfig(chunk_bytes=chunk_bytes, image_format="png"))
    t0 = time.monotonic()
    for k in range(count):
        rec.frame(k, t0 + 0.05 * k, _image(k))
        rec.event(TICK, t0 + 0.05 * k, {"seq": k})
    rec.close()
    return path.read_bytes()


def test_truncated_file_reads_up_to_its_last_complete_chunk(tmp_path):
    data = _many_chunks(tmp_path / "full.mcap", 4096, 60)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    back = read_recording(cut)
    assert back.truncated is not None
    seqs = [e["seq"] for e in back.of(TICK)]
    assert 0 < len(seqs) < 60 and seqs == list(range(len(seqs)))


def test_corrupt_chunk_stops_reading_there(tmp_path):
    data = bytearray(_many_chunks(tmp_path / "full.mcap", 2048, 40))
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(64)  # damage a chunk in the middle
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    back = read_recording(bad)
    assert back.truncated is not None
    assert 0 < len(back.of(TICK)) < 40


@pytest.mark.parametrize("content, message", [
    (b"", "not an MCAP file"),
    (b"hello world, this is not a recording at all" * 10, "not an MCAP file"),
    (b"\x89MCAP0\r\n", "damaged before its first complete chunk"),
])
def test_bad_files_give_clear_errors(tmp_path, content, message):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=message):
        read_recording(path)


def test_foreign_mcap_is_named_as_such(tmp_path):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="test")
        sid = writer.register_schema("x", "jsonschema", b"{}")
        ch = writer.register_channel("/chatter", "json", sid)
        writer.add_message(ch, log_time=1, data=json.dumps({"a": 1}).encode(), publish_time=1)
        writer.finish()
    with pytest.raises(RecordingError, match="not a statrack recording"):
        read_recording(path)


def test_replay_cli_reports_bad_files_without_traceback(tmp_path, capsys):
    missing = tmp_path / "nothing.mcap"
    assert main(["replay", str(missing)]) == 2
    assert "recording not found" in capsys.readouterr().err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00" * 100)
    assert main(["replay", str(junk)]) == 2
    err = capsys.readouterr().err
    assert "not an MCAP file" in err and "Traceback" not in err


def _steps(recording) -> list[tuple]:
    return [(s.event, s.truth, s.image) for s in recording.steps()]


def test_the_lazy_reader_gives_what_the_whole_file_reader_gives(tmp_path):
    path = tmp_path / "run.mcap"
    rec = Recorder(path, RUN, RecordingConfig(image_format="png", chunk_bytes=4096, image_fps=10.0))
    t0 = time.monotonic()
    for k in range(30):  # 20 fps offered, 10 stored
        t = t0 + 0.05 * k
        rec.frame(k, t, _image(k))
        rec.truth(k, t, SimpleNamespace(box=(1.0, 2.0, 3.0, 4.0), visibility=1.0, in_view=True,
                                        target_ned=(float(k), 2.0 * k, 0.0)))
        rec.event(MEASUREMENT, t, {"seq": 2 * k, "frame_index": k, "capture_time": t})
        rec.event(TICK, t, {"seq": 2 * k + 1, "now": t})
    rec.safety_event(t0 + 0.3, "stale", "no vision result")
    rec.close({"end_state": "hold"})
    whole, lazy = read_recording(path), open_recording(path)
    assert lazy.config == whole.config and lazy.summary is None  # nothing read past the config yet
    assert _steps(lazy) == _steps(whole)  # every event with its frame's truth and image, in order
    assert sum(s.image is not None for s in lazy.steps()) == len(whole.images) == 15
    assert lazy.complete and lazy.summary == whole.summary and lazy.safety == whole.safety
    wanted = [0, 1, 2, 2, 4, 29]  # stored, not stored, twice, ..., past the last stored one
    got = list(lazy.images_for(wanted))
    assert [g is None for g in got] == [False, True, False, False, False, True]
    assert all(np.array_equal(a, b) for a, b in zip(got, whole.images_for(wanted)) if a is not None)
    assert np.array_equal(lazy.truth_path(), whole.truth_path()) and lazy.truth_path().shape == (30, 2)


def test_the_lazy_reader_stops_where_the_whole_file_reader_stops(tmp_path, caplog):
    data = _many_chunks(tmp_path / "full.mcap", 4096, 60)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with caplog.at_level("WARNING", logger="companion.recording_stream"):
        lazy = open_recording(cut)
        events = [s.event for s in lazy.steps()]
        list(lazy.steps())  # a second pass: the same stop, no second warning
    warnings = [r.getMessage() for r in caplog.records]
    assert warnings == [f"{cut}: read up to the last complete chunk ({lazy.truncated})"]
    whole = read_recording(cut)
    assert lazy.truncated is not None and lazy.truncated == whole.truncated and not lazy.complete
    assert events == whole.events and 0 < len(events) < 60


@pytest.mark.parametrize("content, message", [
    (b"", "not an MCAP file"),
    (b"\x89MCAP0\r\n", "damaged before its first complete chunk"),
])
def test_the_lazy_reader_refuses_bad_files_on_opening(tmp_path, content, message):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=message):
        open_recording(path)
    with pytest.raises(RecordingError, match="recording not found"):
        open_recording(tmp_path / "missing.mcap")
