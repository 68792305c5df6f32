"""The box filter takes a box far from its prediction only when the tracker's previous box agrees
with it: a one-frame jump to a look-alike is refused, a box the track moved along is taken.

The numbers are the demo mission's second crossing: the target's box about (278, 210, 75, 62);
the look-alike's answer (317, 273, 72, 65), 70 px away, came after the tracker had reported the
target not found for half a second, when the filter's gate had opened wide enough to take it
(7.5 sigma in that flight; here, with a target standing still, 7.0 after 0.7 s)."""

import math

import numpy as np

from companion.filter import BoxFilter, FilterConfig
from companion.replay import build_pipeline

TARGET = np.array([278.0, 210.0, 75.0, 62.0])
LOOKALIKE = (317.0, 273.0, 72.0, 65.0)
LAST = 2.95  # the last of 60 frames at 20 Hz


def _tracked_then_not_found(cfg: FilterConfig) -> BoxFilter:
    """Three seconds on the target, then "not found" frames (the tracker keeps its box, scored
    below the filter's min_score) for 0.65 s."""
    rng = np.random.default_rng(0)
    f = BoxFilter(cfg)
    for k in range(60):
        assert f.update(tuple(TARGET + rng.normal(0.0, 2.0, 4)), 0.85, 0.05 * k)
    for k in range(1, 14):
        assert not f.update(tuple(TARGET), 0.2, LAST + 0.05 * k)
    return f


def test_a_one_frame_jump_to_a_look_alike_is_refused_and_taken_only_when_it_repeats():
    f = _tracked_then_not_found(FilterConfig())
    assert not f.update(LOOKALIKE, 0.79, LAST + 0.7)
    assert f.update(LOOKALIKE, 0.79, LAST + 0.75), "the track moved there: the second frame is believed"


def test_without_the_rule_the_filter_took_the_jump():
    """Why the rule exists: the gate alone (8 sigma) lets the same answer in after that coast."""
    f = _tracked_then_not_found(FilterConfig(box_confirm_mahalanobis=math.inf))
    assert f.update(LOOKALIKE, 0.79, LAST + 0.7)


def test_a_box_near_the_prediction_needs_no_confirmation():
    """Back on the target right after a refused jump: the previous box (the look-alike) does not
    agree with it, and it does not need to."""
    f = _tracked_then_not_found(FilterConfig())
    assert not f.update(LOOKALIKE, 0.79, LAST + 0.7)
    assert f.update((280.0, 211.0, 75.0, 62.0), 0.6, LAST + 0.75)


def test_far_boxes_are_still_refused_however_often_they_repeat():
    f = _tracked_then_not_found(FilterConfig())
    far = (560.0, 400.0, 75.0, 62.0)
    assert not any(f.update(far, 0.9, LAST + 0.7 + 0.05 * k) for k in range(3))


def test_recordings_made_before_the_rule_replay_without_it():
    camera = {"width": 640, "height": 480, "hfov_deg": 80.0, "mount_pitch_deg": -45.0}
    mission = {"follow": {}, "safety": {}, "filter": {"min_score": 0.3}}
    old = build_pipeline({"mission": mission, "camera": camera})
    assert math.isinf(old.filter_cfg.box_confirm_mahalanobis) and old.filter_cfg.guide_tracker is False
    flown = {**mission, "filter": {"box_confirm_mahalanobis": 4.0, "guide_tracker": True}}
    assert build_pipeline({"mission": flown, "camera": camera}).filter_cfg.box_confirm_mahalanobis == 4.0
