"""The scripted `make run` scenario: turns both ways, stop-and-go, a crossing look-alike, a bridge."""

import math

import numpy as np
import pytest

from sim_bridge.world import World, WorldConfig, demo_world

DELAY = 20.0


@pytest.fixture(scope="module")
def world():
    return World.build(demo_world(0, start_ne=(15.0, 0.0), start_delay_s=DELAY, duration_s=200.0, ground_px=256))


def _states(obj, t0, t1, rate=10.0):
    return np.array([obj.state(t) for t in np.arange(t0, t1, 1.0 / rate)])


def test_target_waits_then_drives_within_reach(world):
    waiting = _states(world.target, 0.0, DELAY - 0.5)
    assert np.allclose(waiting[:, :2], [15.0, 0.0])
    moving = _states(world.target, DELAY, DELAY + 140.0)
    assert np.hypot(moving[:, 0], moving[:, 1]).max() < 90.0  # inside the ground and the geofence


def test_turns_both_ways_and_stops(world):
    s = _states(world.target, DELAY, DELAY + 125.0)
    speed = np.hypot(s[:, 3], s[:, 4])
    heading_rate = np.diff(np.unwrap(s[:, 2])) * 10.0
    assert heading_rate.max() > 0.15 and heading_rate.min() < -0.15
    stopped = speed < 0.2
    # at least two separate halts of 2 s or more after the start
    runs, length = [], 0
    for flag in stopped[10:]:
        length = length + 1 if flag else 0
        if length == 20:
            runs.append(True)
    assert len(runs) >= 2


def test_lookalike_crosses_in_front_of_the_target(world):
    t = DELAY + 40.0
    gap = [math.hypot(*(world.target.state(u)[:2] - world.distractors[0].state(u)[:2]))
           for u in np.arange(t - 5, t + 5, 0.1)]
    assert min(gap) < 10.0
    far = math.hypot(*(world.target.state(DELAY + 10)[:2] - world.distractors[0].state(DELAY + 10)[:2]))
    assert far > 50.0  # it comes from elsewhere


def test_bridge_spans_the_road_at_its_time(world):
    (bridge,) = world.bridges
    n, e, heading = world.target.state(DELAY + 75.0)[:3]
    assert math.hypot(bridge.north - n, bridge.east - e) < 1e-6
    assert abs(math.cos(bridge.heading - heading)) < 1e-6  # across the target's direction


def test_script_rows_are_checked():
    with pytest.raises(ValueError, match="script rows"):
        WorldConfig(script=(("jump", 3.0, 1.0, 0.0),))
    with pytest.raises(ValueError, match="script rows"):
        WorldConfig(script=(("straight", 0.0, 1.0, 0.0),))
