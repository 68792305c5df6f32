"""Overlay videos are H.264 MP4 in yuv420p, the one video format every browser plays: written
here, then opened again with PyAV (and OpenCV, as a desktop player would) and compared."""

import av
import cv2
import numpy as np
import pytest

from companion.video_file import Mp4Writer, VideoError, even_size, write_mp4


def _frames(n: int, width: int, height: int) -> list[np.ndarray]:
    """Smooth BGR frames that change from one to the next (a gradient and a moving square), so
    a wrong frame order or size shows in the pixels."""
    xs = np.linspace(0, 255, width, dtype=np.float64)[None, :]
    ys = np.linspace(0, 255, height, dtype=np.float64)[:, None]
    frames = []
    for k in range(n):
        bgr = np.empty((height, width, 3), np.uint8)
        bgr[..., 0] = np.broadcast_to(xs, (height, width))
        bgr[..., 1] = np.broadcast_to(ys, (height, width))
        bgr[..., 2] = 40 + 10 * k
        x = 4 + 3 * k
        bgr[10:30, x:x + 20] = (255, 255, 255)
        frames.append(bgr)
    return frames


def _decode(path) -> tuple[dict, list[np.ndarray]]:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        info = {"codec": stream.codec_context.name, "pix_fmt": stream.codec_context.pix_fmt,
                "size": (stream.codec_context.width, stream.codec_context.height), "rate": float(stream.average_rate)}
        frames = [f.to_ndarray(format="bgr24") for f in container.decode(stream)]
    return info, frames


def test_h264_yuv420p_with_every_frame_at_its_size_and_close_to_what_was_written(tmp_path):
    frames = _frames(12, 96, 64)
    assert write_mp4(tmp_path / "v.mp4", iter(frames), fps=15.0) == 12
    info, back = _decode(tmp_path / "v.mp4")
    assert info["codec"] == "h264" and info["pix_fmt"] == "yuv420p"
    assert info["size"] == (96, 64) and info["rate"] == pytest.approx(15.0)
    assert len(back) == 12
    for written, read in zip(frames, back):
        assert read.shape == written.shape
        assert np.abs(read.astype(np.int16) - written).mean() < 4.0
    # the moving square is where it was drawn in each frame, so the frames are in order
    assert back[0][20, 10].min() > 200 and back[-1][20, 10 + 3 * 11].min() > 200
    assert back[-1][20, 10].min() < 200
    # the index (moov) comes before the data, so a browser plays the file while it downloads
    head = (tmp_path / "v.mp4").read_bytes()[:4096]
    assert head.find(b"moov") != -1 and (head.find(b"mdat") == -1 or head.find(b"moov") < head.find(b"mdat"))


def test_opencv_reads_it_back_as_a_player_would(tmp_path):
    frames = _frames(5, 64, 48)
    write_mp4(tmp_path / "v.mp4", frames, fps=10.0)
    cap = cv2.VideoCapture(str(tmp_path / "v.mp4"))
    read = []
    while (got := cap.read())[0]:
        read.append(got[1])
    cap.release()
    assert len(read) == 5 and read[0].shape == (48, 64, 3)
    assert np.abs(read[2].astype(np.int16) - frames[2]).mean() < 4.0


def test_odd_sizes_are_padded_by_a_copy_of_the_edge_not_cropped(tmp_path):
    assert even_size(65, 47) == (66, 48) and even_size(64, 48) == (64, 48)
    frames = _frames(3, 65, 47)
    for f in frames:
        f[:, -1] = (0, 0, 255)  # the last column and row must survive
        f[-1, :] = (0, 0, 255)
    write_mp4(tmp_path / "odd.mp4", frames, fps=10.0)
    info, back = _decode(tmp_path / "odd.mp4")
    assert info["size"] == (66, 48) and len(back) == 3
    assert np.abs(back[1][:47, :65].astype(np.int16) - frames[1]).mean() < 4.0
    red = np.array([0, 0, 255])
    assert np.abs(back[1][20, 64].astype(int) - red).max() < 60  # the drawn column is there
    assert np.abs(back[1][20, 65].astype(int) - red).max() < 60  # and its copy pads the frame


def test_frames_of_the_wrong_size_and_empty_videos_are_errors(tmp_path):
    with Mp4Writer(tmp_path / "v.mp4", 32, 32, fps=5.0) as writer:
        writer.write(np.zeros((32, 32, 3), np.uint8))
        with pytest.raises(VideoError, match="expected \\(32, 32, 3\\) uint8"):
            writer.write(np.zeros((30, 32, 3), np.uint8))
    assert writer.frames == 1
    with pytest.raises(VideoError, match="no frames"):
        write_mp4(tmp_path / "none.mp4", [], fps=5.0)
    with pytest.raises(VideoError, match="frame rate"):
        Mp4Writer(tmp_path / "v.mp4", 32, 32, fps=0.0)
    (tmp_path / "file").write_text("")
    with pytest.raises(VideoError, match="cannot write a video"):
        Mp4Writer(tmp_path / "file" / "v.mp4", 32, 32, fps=5.0)
