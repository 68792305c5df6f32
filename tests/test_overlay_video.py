"""The overlay video tells a found box from one the tracker kept without seeing the target."""

from pathlib import Path

import av
import cv2
import numpy as np

from companion.overlay_video import write_overlay_video
from companion.recording_reader import Recording
from companion.replay import FrameRow, ReplayResult

BOX = (200.0, 150.0, 240.0, 180.0)


def _top_edge_colour(image: np.ndarray) -> np.ndarray:
    """Mean BGR of the box's top edge, away from the corners."""
    x, y, w, _ = (int(v) for v in BOX)
    return image[y - 1:y + 2, x + 20:x + w - 20].reshape(-1, 3).mean(axis=0)


def test_kept_boxes_are_drawn_grey_and_found_ones_green(tmp_path):
    black = np.zeros((480, 640, 3), np.uint8)
    png = cv2.imencode(".png", black)[1].tobytes()
    rec = Recording(Path("synthetic.mcap"), {}, [], images={i: ("png", png) for i in range(6)})
    rows = [FrameRow(i, i * 0.1, BOX, 0.9 if i < 3 else 0.2, None, None, BOX, found=i < 3) for i in range(6)]
    out = write_overlay_video(rec, ReplayResult({}, rows, []), tmp_path / "v.mp4", progress=False)
    assert out["frames"] == 6
    with av.open(str(tmp_path / "v.mp4")) as container:  # H.264, which a browser plays
        assert container.streams.video[0].codec_context.name == "h264"
    cap = cv2.VideoCapture(str(tmp_path / "v.mp4"))
    frames = []
    while (got := cap.read())[0]:
        frames.append(got[1])
    cap.release()
    assert len(frames) == 6
    b, g, r = _top_edge_colour(frames[1])
    assert g > r + 60 and g > b + 60, (b, g, r)  # green
    b, g, r = _top_edge_colour(frames[4])
    assert min(b, g, r) > 80 and max(b, g, r) - min(b, g, r) < 30, (b, g, r)  # grey
