"""An image folder is a camera that plays at a frame rate on the mission's clock, skips what a
slow reader had no time for, and then ends (an event the mission acts on)."""

import cv2
import numpy as np
import pytest

from companion.clock import LockstepClock
from companion.sources import FolderSource, SourceError, source_ended


def _folder(tmp_path, n=10):
    for k in range(n):
        image = np.full((24, 32, 3), 10 * k, np.uint8)
        cv2.imwrite(str(tmp_path / f"{k:04d}.png"), image)
    return tmp_path


def test_frames_come_at_the_frame_rate_and_then_the_source_ends(tmp_path):
    clock = LockstepClock()  # no simulator: pure simulated time
    source = FolderSource(_folder(tmp_path), fps=10.0, clock=clock)
    seen = []
    with clock.participant():
        for _ in range(40):
            frame = source.read()
            if frame is not None:
                seen.append((frame.index, round(frame.capture_time, 3), int(frame.image[0, 0, 0])))
            if source_ended(source) and frame is None:
                break
            clock.sleep(0.05)  # a reader twice as fast as the frames
        end = clock.now()
    assert [s[0] for s in seen] == list(range(10))  # each frame once, in order
    assert [s[1] for s in seen] == [round(k / 10, 3) for k in range(10)]  # stamped at its own time
    assert seen[3][2] == 30  # the image itself (BGR on disk, RGB here, grey either way)
    assert end == pytest.approx(1.0, abs=0.051)  # ended once the last frame's time had passed


def test_a_slow_reader_gets_the_newest_frame(tmp_path):
    clock = LockstepClock()
    source = FolderSource(_folder(tmp_path), fps=10.0, clock=clock)
    indices = []
    with clock.participant():
        while not source_ended(source):
            frame = source.read()
            if frame is not None:
                indices.append(frame.index)
            clock.sleep(0.35)
    assert indices == [0, 3, 7, 9]  # the last frame is delivered before the end


def test_empty_or_missing_folders_and_bad_rates_are_clear_errors(tmp_path):
    with pytest.raises(SourceError, match="no images"):
        FolderSource(tmp_path)
    with pytest.raises(SourceError, match="not found"):
        FolderSource(tmp_path / "nothing")
    with pytest.raises(SourceError, match="frame rate"):
        FolderSource(_folder(tmp_path, 2), fps=0.0)
