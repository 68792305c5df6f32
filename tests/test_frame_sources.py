"""Frame sources: newest frame only, capture stamps, and reopening a failing source."""

import time

import cv2
import numpy as np
import pytest

from companion.clock import LockstepClock
from companion.sources import FolderSource, SourceError, VideoSource


def _video(path, frames=40):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    assert writer.isOpened()
    for i in range(frames):
        img = np.zeros((48, 64, 3), np.uint8)
        img[:, :, 2] = i * 5  # red grows with the frame index (BGR on disk)
        writer.write(img)
    writer.release()


def test_video_file_gives_rgb_frames_newest_first_and_ends(tmp_path):
    path = tmp_path / "clip.avi"
    _video(path)
    src = VideoSource(str(path))
    try:
        time.sleep(0.5)  # the grabber runs ahead while we are "busy"
        frame = src.read()
        assert frame is not None and frame.image.shape == (48, 64, 3)
        assert frame.image[0, 0, 0] > 20 and frame.image[0, 0, 2] == 0, "RGB, and not the first frame: frames skipped"
        nxt = src.read()
        assert nxt is None or nxt.index > frame.index  # the same frame is never returned twice
        assert frame.capture_time <= time.monotonic()
        deadline = time.monotonic() + 5
        while not src.ended and time.monotonic() < deadline:
            time.sleep(0.05)
        assert src.ended
    finally:
        src.close()


def test_missing_source_is_retried_with_back_off(tmp_path):
    src = VideoSource(str(tmp_path / "camera_not_there.avi"), backoff_s=(0.05, 0.2))
    try:
        deadline = time.monotonic() + 10.0
        while src.failures < 3 and time.monotonic() < deadline:  # back-off 0.05, 0.1, 0.2 s
            assert src.read() is None
            time.sleep(0.02)
        assert src.read() is None and src.failures >= 3
    finally:
        src.close()


def test_folder_source_skips_unreadable_images_and_reports_empty_folders(tmp_path):
    (tmp_path / "img").mkdir()
    cv2.imwrite(str(tmp_path / "img" / "0001.jpg"), np.full((10, 12, 3), 200, np.uint8))
    (tmp_path / "img" / "0002.jpg").write_bytes(b"not a jpeg")
    cv2.imwrite(str(tmp_path / "img" / "0003.jpg"), np.full((10, 12, 3), 100, np.uint8))
    clock = LockstepClock()  # pure simulated time: one read per frame period
    src = FolderSource(tmp_path, fps=10.0, clock=clock)
    frames = []
    with clock.participant():
        for _ in range(4):
            frames.append(src.read())
            clock.sleep(0.1)
    assert [f.index if f is not None else None for f in frames] == [0, None, 2, None]  # 0002.jpg skipped
    assert src.ended
    (tmp_path / "empty").mkdir()
    with pytest.raises(SourceError, match="no images"):
        FolderSource(tmp_path / "empty")
