"""The observer that scores a flight against the simulator's truth, apart from any flight: what
counts as a frame, which truth a tick is measured against, and the truth tracker's rule."""

from types import SimpleNamespace

import pytest

from companion.truth_score import TruthScore, truth_from_record
from companion.truth_tracker import TruthTracker


def _truth(box, in_view=True, visibility=1.0, target=(0.0, 0.0, 0.0)):
    return SimpleNamespace(box=box, in_view=in_view, visibility=visibility, target_ned=target)


def test_frames_ticks_and_the_report():
    score = TruthScore(standoff_m=10.0, height_m=5.0)
    score.tick(0.0, (0.0, 0.0, -5.0))  # before any frame: nothing to measure against
    score.frame(_truth((0, 0, 10, 10)), (0, 0, 10, 10), initial=True)  # the acquisition frame
    score.tick(0.05, (12.0, 0.0, -5.0))  # 12 m from the target: 2 m past the standoff
    score.frame(_truth((0, 0, 10, 10), target=(0.0, 3.0, 0.0)), (5, 0, 10, 10))  # IoU 50/150
    score.frame(_truth(None, in_view=False, target=(0.0, 3.0, 0.0)), (5, 0, 10, 10))  # out of view: no IoU
    score.tick(0.10, (0.0, 3.0, -6.0))  # right above the target: 10 m short of the standoff, 1 m high
    r = score.report()
    assert r["in_view_fraction"] == 0.5  # the initial frame does not count
    assert r["tracker_iou_mean"] == pytest.approx(50 / 150)
    assert r["distance_error_m"]["n"] == 2 and r["distance_error_m"]["mean"] == pytest.approx((2.0 - 10.0) / 2)
    assert r["height_error_m"]["mean"] == pytest.approx(0.5)
    assert TruthScore.empty_report() == {"in_view_fraction": None, "tracker_iou_mean": None,
                                         "distance_error_m": {"mean": None, "rms": None, "n": 0},
                                         "height_error_m": {"mean": None, "rms": None, "n": 0}}


def test_a_recorded_truth_reads_like_the_simulators():
    t = truth_from_record({"box": [1, 2, 3, 4], "visibility": 0.5, "in_view": True, "target_ned": [1.0, 2.0, 0.0]})
    assert t.box == (1.0, 2.0, 3.0, 4.0) and t.visibility == 0.5 and t.in_view and t.target_ned == [1.0, 2.0, 0.0]
    assert truth_from_record(None) is None


def test_the_truth_tracker_sees_what_is_mostly_visible():
    tracker = TruthTracker()
    tracker.init(None, (1, 1, 5, 5))
    seen = tracker.update_frame(SimpleNamespace(truth=_truth((10, 10, 20, 20), visibility=0.9)))
    assert seen.found and seen.valid and seen.box == (10.0, 10.0, 20.0, 20.0)
    hidden = tracker.update_frame(SimpleNamespace(truth=_truth((12, 10, 20, 20), visibility=0.2)))
    assert not hidden.found and not hidden.valid and hidden.box == (12.0, 10.0, 20.0, 20.0)
    gone = tracker.update_frame(SimpleNamespace(truth=_truth(None, in_view=False, visibility=0.0)))
    assert not gone.found and gone.box == (12.0, 10.0, 20.0, 20.0)  # where it was last
