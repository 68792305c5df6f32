"""The box filter smooths the box's size but does not extrapolate it (box_size_model "walk").

The search region is the filter's prediction and the tracker's damped size starts from it, so
an extrapolated shrinking trend fed on itself: in demo seed 2 the box went from 45 to 10 px
in two seconds while the target stayed 45 px wide.
"""

import pytest

from companion.filter import BoxFilter, FilterConfig

DT = 0.05


def _shrinking(model: str) -> BoxFilter:
    """A box moving right at 100 px/s while its measured size falls 1 px a frame, 60 -> 40."""
    f = BoxFilter(FilterConfig(box_size_model=model))
    for k in range(21):
        assert f.update((100.0 + 5.0 * k, 100.0, 60.0 - k, 60.0 - k), 0.9, k * DT)
    return f


def test_walk_predicts_the_smoothed_size_and_still_extrapolates_the_centre():
    f = _shrinking("walk")
    x, y, w, h = f.box_at(20 * DT + 0.5)
    assert 40.0 <= w <= 46.0 and 40.0 <= h <= 46.0  # near the last sizes, not below them
    assert f.box_at(20 * DT + 0.5)[2] == pytest.approx(f.box_at(20 * DT)[2])
    centre = x + w / 2
    assert centre == pytest.approx(100.0 + 5.0 * 20 + 40.0 / 2 + 100.0 * 0.5, abs=6.0)


def test_velocity_carries_the_trend_forward():
    f = _shrinking("velocity")
    _, _, w, _ = f.box_at(20 * DT + 0.5)
    assert w < 35.0  # half a second more of shrinking at ~20 px/s


def test_walk_follows_a_real_size_change_within_a_few_frames():
    f = BoxFilter(FilterConfig())
    for k in range(10):
        f.update((200.0, 200.0, 40.0, 40.0), 0.9, k * DT)
    for k in range(10, 20):  # the target doubles in size (the drone closes in)
        f.update((190.0, 190.0, 60.0, 60.0), 0.9, k * DT)
    assert f.box_at(19 * DT)[2] > 56.0


def test_unknown_size_model_is_refused():
    with pytest.raises(ValueError, match="box_size_model"):
        FilterConfig(box_size_model="constant")
    with pytest.raises(ValueError, match="box_size_rate_px"):
        FilterConfig(box_size_rate_px=0.0)
    assert FilterConfig().box_size_model == "walk"  # what missions fly by default
