"""The box filter's gate (FilterConfig.box_gate_mahalanobis, 8 by default): at 5, a look-alike's
box right after a missed frame is refused and a target that turns and speeds up in the image is
not; at the default the look-alike's box is taken.

The numbers are the demo mission's second pass as a slow companion (5.5 frames/s) flew it with
the mirror average: the target held at (314, 242) in the image, one frame scored 0.29, then the
tracker answered on the look-alike 75 px away with score 0.75, gate distance 6.7. The default
stays 8 (docs/experiments/2026-12-17-box-gate-rule.md: the target's own boxes reach 5.8 where it
comes out from under the bridge); the setting is there for `--filter box_gate_mahalanobis=5`."""

import math

import numpy as np
import pytest

from companion.filter import BoxFilter, FilterConfig

TARGET_SIZE = (68.0, 64.0)
LOOKALIKE_BOX = (346 - 34, 315 - 34, 68.0, 68.0)


def _box(cx: float, cy: float, w: float = TARGET_SIZE[0], h: float = TARGET_SIZE[1]):
    return cx - w / 2, cy - h / 2, w, h


def _held_target_then_miss(cfg: FilterConfig, dt: float) -> tuple[BoxFilter, float]:
    rng = np.random.default_rng(0)
    f = BoxFilter(cfg)
    t = 0.0
    for _ in range(int(10 / dt)):
        assert f.update(_box(314 + rng.normal(0, 1.5), 242 + rng.normal(0, 1.5)), 0.88, t)
        t += dt
    f.update(_box(314, 242), 0.29, t, found=False)  # the missed frame: the kept box, not a sighting
    return f, t + dt


GATE5 = FilterConfig(box_gate_mahalanobis=5.0)


def test_the_lookalike_after_a_miss_is_refused_at_gate_5():
    f, t = _held_target_then_miss(GATE5, dt=0.18)
    assert not f.update(LOOKALIKE_BOX, 0.75, t)
    cx = f.box_at(t)[0] + f.box_at(t)[2] / 2
    assert abs(cx - 314) < 5, "the estimate stays on the target"
    # ... and the target's own box in the next frame is still taken
    assert f.update(_box(315, 243), 0.6, t + 0.18)


def test_the_default_gate_takes_the_lookalike():
    # pins that the case above is a real gating decision: the default gate (8) accepts it
    assert FilterConfig().box_gate_mahalanobis == 8.0
    f, t = _held_target_then_miss(FilterConfig(), dt=0.18)
    assert f.update(LOOKALIKE_BOX, 0.75, t)


@pytest.mark.parametrize("dt", [0.05, 0.18])
def test_a_turning_speeding_target_stays_inside_gate_5(dt):
    # a target circling at 120 px radius, speeding up from 40 to 120 px/s in the image, with
    # 2 px of tracker noise and its size growing by a third: every box is taken at 5 or 20 Hz
    rng = np.random.default_rng(1)
    f = BoxFilter(GATE5)
    t, angle = 0.0, 0.0
    refused = 0
    while t < 12.0:
        speed = 40.0 + 80.0 * min(t / 8.0, 1.0)
        angle += speed / 120.0 * dt
        grow = 1.0 + t / 36.0
        box = _box(320 + 120 * math.cos(angle) + rng.normal(0, 2), 240 + 120 * math.sin(angle) + rng.normal(0, 2),
                   TARGET_SIZE[0] * grow, TARGET_SIZE[1] * grow)
        refused += not f.update(box, 0.8, t)
        t += dt
    assert refused == 0


def test_a_target_seen_again_after_misses_is_taken_where_it_went_at_gate_5():
    # two missed frames while the target keeps moving at 60 px/s: its next box is ~22 px from
    # where it was held, along its velocity, and is taken
    f = BoxFilter(GATE5)
    dt, t = 0.18, 0.0
    for k in range(40):
        f.update(_box(200 + 60 * t, 240), 0.85, t)
        t += dt
    held = _box(200 + 60 * (t - dt), 240)
    for _ in range(2):
        f.update(held, 0.3, t, found=False)
        t += dt
    assert f.update(_box(200 + 60 * t, 240), 0.7, t)


def test_filter_overrides_parse_types_and_name_bad_settings():
    cfg = FilterConfig().with_overrides(["box_gate_mahalanobis=6.5", "guide_tracker=false", "reacquire_sightings=3"])
    assert cfg.box_gate_mahalanobis == 6.5 and cfg.guide_tracker is False and cfg.reacquire_sightings == 3
    with pytest.raises(ValueError, match="KEY one of"):
        FilterConfig().with_overrides(["box_gate=5"])
    with pytest.raises(ValueError, match="box_gate_mahalanobis"):
        FilterConfig().with_overrides(["box_gate_mahalanobis=wide"])
    with pytest.raises(ValueError, match="true or false"):
        FilterConfig().with_overrides(["guide_tracker=maybe"])
    with pytest.raises(ValueError, match="positive"):
        FilterConfig().with_overrides(["box_gate_mahalanobis=0"])
