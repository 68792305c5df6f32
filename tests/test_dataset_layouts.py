"""Dataset readers on miniature copies of each real on-disk layout, built here."""

import json

import cv2
import numpy as np
import pytest

from tracker.frame_folders import DatasetLayoutError
from training.datasets.coco import COCO17
from training.datasets.got10k import GOT10k
from training.datasets.lasot import LaSOT
from training.datasets.otb import OTBFolders
from training.datasets.trackingnet import TrackingNet


def _jpg(path, value, shape=(24, 32)):
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.zeros((*shape, 3), np.uint8)
    img[..., 2] = value  # red in BGR: the reader must return it as RGB channel 0
    assert cv2.imwrite(str(path), img)


def _boxes(n):
    return "\n".join(f"{i},{i + 1},10,8" for i in range(n)) + "\n"


def test_got10k_visibility_from_absence_and_cover(tmp_path):
    seq = tmp_path / "train" / "GOT-10k_Train_000001"
    for i in range(4):
        _jpg(seq / f"{i + 1:08d}.jpg", 200)
    (seq / "groundtruth.txt").write_text(_boxes(4))
    (seq / "absence.label").write_text("0\n1\n0\n0\n")
    (seq / "cover.label").write_text("8\n0\n0\n3\n")
    (tmp_path / "train" / "list.txt").write_text("GOT-10k_Train_000001\n")
    ds = GOT10k(tmp_path)
    assert len(ds) == 1 and ds.sequence_name(0) == "GOT-10k_Train_000001"
    anno = ds.annotation(0)
    assert anno.visible.tolist() == [True, False, False, True]
    assert np.allclose(anno.boxes[2], (2, 3, 10, 8))
    frame = ds.frame(0, 3)
    assert frame.shape == (24, 32, 3) and frame[0, 0, 0] > 190 and frame[0, 0, 2] < 10


def test_got10k_wrong_layout_names_the_path(tmp_path):
    with pytest.raises(DatasetLayoutError, match=str(tmp_path / "train")):
        GOT10k(tmp_path)
    seq = tmp_path / "train" / "GOT-10k_Train_000002"
    seq.mkdir(parents=True)
    (seq / "groundtruth.txt").write_text(_boxes(2))
    ds = GOT10k(tmp_path)
    with pytest.raises(DatasetLayoutError, match="absence.label"):
        ds.annotation(0)
    (tmp_path / "train" / "list.txt").write_text("GOT-10k_Train_999999\n")
    with pytest.raises(DatasetLayoutError, match="missing"):
        GOT10k(tmp_path)


def test_lasot_occlusion_out_of_view_and_one_based_boxes(tmp_path):
    seq = tmp_path / "airplane" / "airplane-1"
    for i in range(3):
        _jpg(seq / "img" / f"{i + 1:08d}.jpg", 50)
    (seq / "groundtruth.txt").write_text("1,1,10,10\n5,6,10,10\n7,8,0,0\n")
    (seq / "full_occlusion.txt").write_text("0,1,0")
    (seq / "out_of_view.txt").write_text("0,0,0")
    ds = LaSOT(tmp_path)
    assert ds.sequence_name(0) == "airplane-1"
    anno = ds.annotation(0)
    assert anno.visible.tolist() == [True, False, False]  # occluded; zero-area box
    assert np.allclose(anno.boxes[0], (0, 0, 10, 10))
    assert ds.frame(0, 2).shape == (24, 32, 3)
    assert len(LaSOT(tmp_path, sequences=["airplane-1"])) == 1
    (seq / "out_of_view.txt").write_text("0,0")
    ds2 = LaSOT(tmp_path)
    with pytest.raises(DatasetLayoutError, match="out_of_view.txt: 2 labels for 3 frames"):
        ds2.annotation(0)


def test_trackingnet_chunks_frames_from_zero(tmp_path):
    for chunk in (0, 1):
        base = tmp_path / f"TRAIN_{chunk}"
        for i in range(3):
            _jpg(base / "frames" / f"vid{chunk}" / f"{i}.jpg", 100)
        (base / "anno").mkdir(parents=True)
        (base / "anno" / f"vid{chunk}.txt").write_text(_boxes(3))
    ds = TrackingNet(tmp_path)
    assert [ds.sequence_name(i) for i in range(len(ds))] == ["vid0", "vid1"]
    assert ds.annotation(1).visible.all() and ds.frame(1, 0).shape == (24, 32, 3)
    with pytest.raises(DatasetLayoutError, match="TRAIN_<k>"):
        TrackingNet(tmp_path / "TRAIN_0")


def test_coco_objects_as_one_frame_sequences(tmp_path):
    _jpg(tmp_path / "train2017" / "000000000001.jpg", 10)
    (tmp_path / "annotations").mkdir()
    (tmp_path / "annotations" / "instances_train2017.json").write_text(json.dumps({
        "images": [{"id": 1, "file_name": "000000000001.jpg"}],
        "annotations": [{"image_id": 1, "bbox": [2, 3, 10, 12], "iscrowd": 0, "segmentation": [[0, 0]]},
                        {"image_id": 1, "bbox": [0, 0, 5, 5], "iscrowd": 1},
                        {"image_id": 1, "bbox": [1, 1, 0, 4], "iscrowd": 0}],
    }))
    ds = COCO17(tmp_path)
    assert len(ds) == 1 and ds.is_image_dataset
    assert np.allclose(ds.annotation(0).boxes, [[2, 3, 10, 12]])
    assert ds.frame(0, 0).shape == (24, 32, 3)
    (tmp_path / "annotations" / "instances_train2017.json").write_text("{\"images\": []}")
    with pytest.raises(DatasetLayoutError, match="not a COCO instances file"):
        COCO17(tmp_path)


def test_otb_folders_absent_rows_and_exclusion(tmp_path):
    for name in ("seqA", "seqB"):
        for i in range(3):
            _jpg(tmp_path / name / "img" / f"{i + 1:08d}.jpg", 80)
        (tmp_path / name / "groundtruth_rect.txt").write_text("1,2,10,10\n0,0,0,0\n3\t4\t10\t10\n")
    ds = OTBFolders(tmp_path, exclude=["seqB"])
    assert len(ds) == 1 and ds.sequence_name(0) == "seqA"
    assert ds.annotation(0).visible.tolist() == [True, False, True]
    assert np.allclose(ds.annotation(0).boxes[2], (3, 4, 10, 10))
    with pytest.raises(DatasetLayoutError, match="seqC"):
        OTBFolders(tmp_path, exclude=["seqC"])
    (tmp_path / "seqA" / "groundtruth_rect.txt").write_text("1,2,10,10\n")
    with pytest.raises(DatasetLayoutError, match="3 frames but 1 ground-truth rows"):
        OTBFolders(tmp_path).annotation(0)


def test_real_sot_train_folder_reads_with_its_absent_frames():
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data" / "sot-train"
    if not root.is_dir():
        pytest.skip(f"{root} is not on this machine")
    ds = OTBFolders(root)
    assert len(ds) == 32
    index = ds.sequences.index("uav123_10fps_group3_2")
    anno = ds.annotation(index)
    assert len(anno) == 100 and int((~anno.visible).sum()) == 10  # the manifest's absent_frames
    assert ds.frame(index, 0).ndim == 3
