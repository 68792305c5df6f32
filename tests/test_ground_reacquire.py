"""After a long silence the ground filter re-seeds only on a far track that consecutive frames
confirm, so a lost tracker's stray answers neither move the target nor restart the lost ladder."""

import numpy as np
import pytest

from companion.control import FollowConfig
from companion.filter import FilterConfig, GroundFilter
from companion.geometry import CameraModel
from companion.pipeline import FollowPipeline, Pose

DT = 0.05


def _lost_filter(**cfg) -> GroundFilter:
    """A target tracked at the origin for 1 s, then 3 s without a sighting."""
    g = GroundFilter(FilterConfig(**cfg))
    for k in range(21):
        assert g.update(np.array([0.0, 0.0]), k * DT)
    return g


def test_stray_far_points_between_misses_do_not_reseed():
    g = _lost_filter()
    t = 4.0
    for k in range(40):  # one stray sighting in every four frames, 30 m away
        t += DT
        if k % 4 == 0:
            assert not g.update(np.array([30.0, 5.0]), t)
        else:
            g.miss()
    assert g.last_update == pytest.approx(20 * DT)
    assert np.allclose(g.state_at(t)[:2], [0.0, 0.0], atol=0.5)


def test_consecutive_consistent_far_points_reseed_with_their_velocity():
    g = _lost_filter(reacquire_sightings=5)
    t, accepted = 4.0, []
    for k in range(5):  # the target again, 30 m away, driving east at 6 m/s
        t += DT
        accepted.append(g.update(np.array([30.0, 6.0 * k * DT]), t, measurement_std=0.2))
    assert accepted == [False, False, False, False, True]
    assert g.last_update == t
    assert np.allclose(g.state_at(t)[:2], [30.0, 6.0 * 4 * DT], atol=0.3)
    assert g.state_at(t)[3] > 2.0  # the re-seed carries the confirmed track's velocity


def test_far_points_that_jump_about_never_confirm():
    g = _lost_filter()
    t = 4.0
    rng = np.random.default_rng(0)
    for _ in range(30):
        t += DT
        assert not g.update(rng.uniform(-60.0, 60.0, 2) + np.array([80.0, 0.0]), t, measurement_std=0.3)


def test_one_sighting_reseeds_when_configured_so_and_zero_is_refused():
    g = _lost_filter(reacquire_sightings=1)
    assert g.update(np.array([30.0, 5.0]), 4.0)
    with pytest.raises(ValueError, match="reacquire_sightings"):
        FilterConfig(reacquire_sightings=0)


def test_pipeline_counts_a_frame_without_a_sighting_as_a_miss():
    """Through the pipeline: stray boxes far from the lost target, each followed by a kept
    (not found) box, never make the target measured again."""
    from companion.safety import SafetyConfig
    p = FollowPipeline(CameraModel(), FollowConfig(), SafetyConfig(), FilterConfig())
    pose = Pose((0.0, 0.0, -15.0), 0.0, 0.0, 0.0)
    for k in range(20):
        p.measure(k * DT, (300.0, 200.0, 40.0, 30.0), 0.9, pose)
    seen = p.target_time
    t = 4.0
    for k in range(40):
        t += DT
        if k % 2 == 0:
            p.measure(t, (30.0, 400.0, 40.0, 30.0), 0.5, pose)  # a stray far answer
        else:
            p.measure(t, (30.0, 400.0, 40.0, 30.0), 0.3, pose, found=False)
    assert p.target_time == seen
