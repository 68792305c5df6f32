"""Benchmark readers on generated copies of each published layout; one box convention out."""

import cv2
import numpy as np
import pytest

from tracker.frame_folders import DatasetLayoutError
from training.datasets.benchmarks import load_benchmark, synthetic_sequences


def _frames(folder, n, pattern="{:06d}.jpg", start=1):
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(start, start + n):
        cv2.imwrite(str(folder / pattern.format(i)), np.full((20, 30, 3), 40, np.uint8))


def test_otb_and_dtb70_are_shifted_to_zero_based(tmp_path):
    _frames(tmp_path / "Car" / "img", 3, "{:04d}.jpg")
    (tmp_path / "Car" / "groundtruth_rect.txt").write_text("11\t21\t5\t6\n12 22 5 6\n0,0,0,0\n")
    seq = load_benchmark("otb", tmp_path)[0]
    assert np.allclose(seq.ground_truth[:2], [[10, 20, 5, 6], [11, 21, 5, 6]])
    assert np.isnan(seq.ground_truth[2]).all()
    assert seq.frame(0).shape == (20, 30, 3)
    assert np.allclose(load_benchmark("sot-train", tmp_path)[0].ground_truth[0], (11, 21, 5, 6))
    assert len(load_benchmark("dtb70", tmp_path)) == 1


def test_uav123_with_sub_sequences_from_config_seqs(tmp_path):
    _frames(tmp_path / "data_seq" / "UAV123" / "bird1", 6)
    _frames(tmp_path / "data_seq" / "UAV123" / "car1", 3)
    anno = tmp_path / "anno" / "UAV123"
    (anno / "att").mkdir(parents=True)
    (anno / "bird1_2.txt").write_text("5,5,4,4\nNaN,NaN,NaN,NaN\n7,7,4,4\n")
    (anno / "car1.txt").write_text("1,1,3,3\n2,2,3,3\n3,3,3,3\n")
    (anno / "att" / "car1.txt").write_text("1,0,0,1,0,0,0,0,0,0,0,1\n")
    (tmp_path / "configSeqs.m").write_text(
        "seqUAV123={struct('name','bird1_2','path','D:\\UAV123\\data_seq\\UAV123\\bird1\\','startFrame',4,"
        "'endFrame',6,'nz',6,'ext','jpg','init_rect',[0,0,0,0]),...\n}")
    seqs = {s.name: s for s in load_benchmark("uav123", tmp_path)}
    assert [p.name for p in seqs["bird1_2"].frames] == ["000004.jpg", "000005.jpg", "000006.jpg"]
    assert np.allclose(seqs["bird1_2"].ground_truth[0], (4, 4, 4, 4)) and np.isnan(seqs["bird1_2"].ground_truth[1]).all()
    assert seqs["car1"].attributes["SV"] and seqs["car1"].attributes["FM"] and seqs["car1"].attributes["SOB"]
    assert not seqs["car1"].attributes["ARC"]
    (tmp_path / "configSeqs.m").unlink()
    with pytest.raises(DatasetLayoutError, match="configSeqs.m"):
        load_benchmark("uav123", tmp_path)


def test_visdrone_uavdt_uavtrack112_layouts(tmp_path):
    vd = tmp_path / "visdrone"
    _frames(vd / "sequences" / "uav0000001_00000_s", 2, "img{:07d}.jpg")
    (vd / "annotations").mkdir(parents=True)
    (vd / "annotations" / "uav0000001_00000_s.txt").write_text("1,1,5,5\n2,2,5,5\n")
    (vd / "attributes").mkdir()
    (vd / "attributes" / "uav0000001_00000_s_attr.txt").write_text("0,1,0,0,0,0,0,0,0,0,0,0\n")
    seq = load_benchmark("visdrone2018", vd)[0]
    assert seq.attributes["BC"] and np.allclose(seq.ground_truth[0], (0, 0, 5, 5))

    dt = tmp_path / "uavdt"
    _frames(dt / "UAV-benchmark-S" / "S0101", 2, "img{:06d}.jpg")
    (dt / "anno").mkdir(parents=True)
    (dt / "anno" / "S0101_gt.txt").write_text("10,10,5,5\n11,10,5,5\n")
    (dt / "anno" / "S0101_att.txt").write_text("0,0,0,1,0,0,0,1\n")
    seq = load_benchmark("uavdt", dt)[0]
    assert seq.name == "S0101" and seq.attributes["SO"] and seq.attributes["LO"]

    ut = tmp_path / "uavtrack112"
    _frames(ut / "data_seq" / "air conditioning box1", 2, "{:05d}.jpg")
    (ut / "anno").mkdir(parents=True)
    (ut / "anno" / "air conditioning box1.txt").write_text("3 3 5 5\n4 3 5 5\n")
    assert load_benchmark("uavtrack112", ut)[0].name == "air conditioning box1"
    with pytest.raises(DatasetLayoutError, match="annotation folder"):
        load_benchmark("uavtrack112", tmp_path)
    with pytest.raises(DatasetLayoutError, match="unknown benchmark"):
        load_benchmark("vot2018", tmp_path)


def test_frame_and_box_counts_must_agree(tmp_path):
    _frames(tmp_path / "Car" / "img", 3)
    (tmp_path / "Car" / "groundtruth_rect.txt").write_text("1,1,5,5\n1,1,5,5\n")
    with pytest.raises(DatasetLayoutError, match="3 frames but 2 boxes"):
        load_benchmark("otb", tmp_path)


def test_synthetic_benchmark_renders_on_demand():
    seqs = synthetic_sequences([7, 8], frames=5)
    assert [s.name for s in seqs] == ["synthetic_000007", "synthetic_000008"]
    assert seqs[0].frame(3).shape == (240, 320, 3) and len(seqs[0]) == 5
