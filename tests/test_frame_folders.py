"""The one reader of frame folders and OTB ground truth, as training, evaluation and the
companion (folder sources, `statrack energy --frames`) all use it."""

import cv2
import numpy as np
import pytest

from companion.commands.common import first_box
from companion.sources import FolderSource
from tracker.frame_folders import (IMAGE_SUFFIXES, DatasetLayoutError, frame_folder, image_files, otb_boxes,
                                   otb_frames, otb_sequence_names, read_boxes, read_rgb)
from training.datasets.benchmarks import load_benchmark
from training.datasets.otb import OTBFolders


def _image(path, value):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.full((6, 8, 3), value, np.uint8))


def test_every_image_type_any_reader_took_is_taken_by_all(tmp_path):
    assert {".jpg", ".jpeg", ".png", ".bmp"} <= IMAGE_SUFFIXES
    for k, name in enumerate(["a.jpg", "b.JPEG", "c.png", "d.BMP"]):
        _image(tmp_path / "seq" / "img" / name, 40 * (k + 1))
    (tmp_path / "seq" / "img" / "notes.txt").write_text("not a frame")
    files = image_files(tmp_path / "seq" / "img")
    assert [p.name for p in files] == ["a.jpg", "b.JPEG", "c.png", "d.BMP"]
    (tmp_path / "seq" / "groundtruth_rect.txt").write_text("\n".join(["1,1,2,2"] * 4) + "\n")
    # the training reader, the benchmark reader and the companion's folder source see the same frames
    assert OTBFolders(tmp_path).frame_files(0) == files
    assert load_benchmark("otb", tmp_path)[0].frames == files
    source = FolderSource(tmp_path / "seq")
    assert source.files == files
    assert source.read().image[0, 0, 0] == 40


def test_frame_folder_descends_into_img_only_when_there_is_one(tmp_path):
    (tmp_path / "seq" / "img").mkdir(parents=True)
    assert frame_folder(tmp_path / "seq") == tmp_path / "seq" / "img"
    assert frame_folder(tmp_path / "seq" / "img") == tmp_path / "seq" / "img"


def test_missing_or_empty_frame_folders_are_layout_errors(tmp_path):
    with pytest.raises(DatasetLayoutError, match="expected a folder"):
        image_files(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetLayoutError, match="no images"):
        image_files(tmp_path / "empty")


def test_ground_truth_rows_with_any_separator_and_nan(tmp_path):
    gt = tmp_path / "gt.txt"
    gt.write_text("1,2,3,4\n\n5\t6\t7\t8\n9 10 11 12\nNaN,NaN,NaN,NaN\n")
    boxes = read_boxes(gt)
    assert boxes.shape == (4, 4)
    assert np.array_equal(boxes[:3], [[1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12]])
    assert np.isnan(boxes[3]).all()


@pytest.mark.parametrize("text,message", [("1,2,3,4\n1,2,3\n", r"gt.txt:2: expected 4 numbers"),
                                          ("1,2,3,x\n", r"gt.txt:1: not numbers"),
                                          ("\n\n", "is empty")])
def test_malformed_ground_truth_names_file_and_line(tmp_path, text, message):
    (tmp_path / "gt.txt").write_text(text)
    with pytest.raises(DatasetLayoutError, match=message):
        read_boxes(tmp_path / "gt.txt")


def test_otb_layout_lists_only_sequences_with_ground_truth(tmp_path):
    for name in ("b", "a"):
        _image(tmp_path / name / "img" / "0001.jpg", 10)
        (tmp_path / name / "groundtruth_rect.txt").write_text("1,1,4,4\n")
    (tmp_path / "c" / "img").mkdir(parents=True)  # no ground truth: not a sequence
    (tmp_path / "stray.txt").write_text("")
    assert otb_sequence_names(tmp_path) == ["a", "b"]
    assert [p.name for p in otb_frames(tmp_path, "a")] == ["0001.jpg"]
    assert np.array_equal(otb_boxes(tmp_path, "a"), [[1, 1, 4, 4]])
    with pytest.raises(DatasetLayoutError, match="no <seq>/groundtruth_rect.txt"):
        otb_sequence_names(tmp_path / "c")


def test_first_box_skips_absent_rows_from_the_sequence_or_its_img_folder(tmp_path):
    (tmp_path / "img").mkdir()
    assert first_box(tmp_path) is None
    (tmp_path / "groundtruth_rect.txt").write_text("0,0,0,0\nNaN,NaN,NaN,NaN\n3,4,0,6\n30,20,25,26\n31,20,25,25\n")
    assert first_box(tmp_path) == (30.0, 20.0, 25.0, 26.0)
    assert first_box(tmp_path / "img") == (30.0, 20.0, 25.0, 26.0)
    (tmp_path / "groundtruth_rect.txt").write_text("0,0,0,0\n")
    assert first_box(tmp_path) is None


def test_read_rgb_returns_rgb_and_names_an_unreadable_file(tmp_path):
    bgr = np.zeros((4, 5, 3), np.uint8)
    bgr[..., 2] = 200  # red in OpenCV's order
    cv2.imwrite(str(tmp_path / "red.png"), bgr)
    assert read_rgb(tmp_path / "red.png")[0, 0].tolist() == [200, 0, 0]
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(DatasetLayoutError, match="bad.png"):
        read_rgb(tmp_path / "bad.png")
