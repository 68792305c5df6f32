"""Metrics on hand-made cases with exactly known answers."""

import numpy as np
import pytest

from tracker.base import iou, iou_per_frame, valid_boxes
from training.metrics import aggregate, score_sequence

GT = np.array([[0.0, 0.0, 10.0, 10.0]] * 5)


def test_perfect_tracking_scores_20_of_21_thresholds():
    s = score_sequence(GT.copy(), GT)
    # IoU = 1 beats every threshold but 1.0 itself (IoU > t)
    assert s.auc == pytest.approx(20 / 21) and s.precision == 1.0 and s.norm_precision == 1.0
    assert s.frames_scored == 5


def test_shifted_boxes():
    pred = GT.copy()
    pred[1:, 0] += 5.0  # IoU = 50 / 150 = 1/3; centre error 5 px; normalised 0.5
    s = score_sequence(pred, GT)
    # first frame (the initialisation) succeeds below t = 1; the 4 shifted frames for t <= 0.3
    expected_curve = (np.array([1.0] * 20 + [0.0]) + 4 * np.array([1.0] * 7 + [0.0] * 14)) / 5
    assert np.allclose(s.success_curve, expected_curve)
    assert s.auc == pytest.approx(expected_curve.mean())
    assert s.precision == 1.0  # 5 px <= 20 px
    assert s.norm_precision == pytest.approx(1 / 5)  # only the first frame is within 0.2 of the GT size
    assert s.precision_curve[4] == pytest.approx(1 / 5) and s.precision_curve[5] == 1.0


def test_empty_and_non_finite_predictions_count_as_misses():
    pred = GT.copy()
    pred[1] = (3, 3, 0, 0)
    pred[2] = (np.nan, np.nan, np.nan, np.nan)
    s = score_sequence(pred, GT)
    assert s.success_curve[0] == pytest.approx(3 / 5)
    assert iou_per_frame(pred[1:3], GT[1:3]).tolist() == [0.0, 0.0]


def test_missing_and_zero_area_ground_truth_are_excluded():
    gt = GT.copy()
    gt[2] = np.nan
    gt[3] = (4, 4, 0, 7)
    pred = GT.copy()
    pred[2:4] = (50, 50, 5, 5)  # would be misses if they were scored
    s = score_sequence(pred, gt)
    assert s.frames_scored == 3 and s.auc == pytest.approx(20 / 21)
    nothing = score_sequence(pred, np.full((5, 4), np.nan))
    assert nothing.frames_scored == 0
    assert aggregate([nothing, s]).sequences == 1 and aggregate([nothing, s]).auc == pytest.approx(20 / 21)


def test_first_frame_is_the_initialisation_and_lengths_must_match():
    pred = GT.copy()
    pred[0] = (100, 100, 1, 1)
    assert score_sequence(pred, GT).auc == pytest.approx(20 / 21)
    with pytest.raises(ValueError, match="4 predictions for 5"):
        score_sequence(GT[:4], GT)


def test_benchmark_score_is_the_mean_of_sequence_curves():
    a = score_sequence(GT.copy(), GT)
    shifted = GT.copy()
    shifted[1:, 0] += 5
    b = score_sequence(shifted, GT)
    agg = aggregate([a, b])
    assert agg.auc == pytest.approx((a.auc + b.auc) / 2) and agg.sequences == 2


def test_one_iou_rule_for_single_boxes_and_rows():
    a = np.array([[0, 0, 10, 10], [0, 0, 10, 10], [5, 5, 10, 10], [np.nan, 0, 10, 10], [0, 0, -4, 10],
                  [0, 0, 10, 10], [20, 20, 5, 5]], dtype=float)
    b = np.array([[0, 0, 10, 10], [5, 0, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10],
                  [0, 0, np.inf, 10], [0, 0, 5, 5]], dtype=float)
    expected = [1.0, 50 / 150, 25 / 175, 0.0, 0.0, 0.0, 0.0]
    assert iou_per_frame(a, b) == pytest.approx(expected)
    # a box with one non-finite number is a miss, not a box at 0 (it was one before the rules were merged)
    assert [iou(x, y) for x, y in zip(a, b)] == iou_per_frame(a, b).tolist()
    assert valid_boxes(a).tolist() == [True, True, True, False, False, True, True]
