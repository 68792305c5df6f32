"""A box the tracker kept without seeing the target (TrackResult.found False) is not a sighting.

The runaway it prevents (demo mission, seed 1): the tracker lost the target, kept its box still
in the image, and the pipeline took that box as a measurement. A box fixed in the image is a
ground point fixed to the camera, so the ground filter saw a target fleeing at the vehicle's own
speed, the controller chased it, and the lost ladder never started because the target counted
as measured.
"""

import math

import numpy as np

from companion.control import FollowConfig
from companion.filter import BoxFilter, FilterConfig
from companion.geometry import CameraModel
from companion.pipeline import CMD_HOLD, FollowPipeline, MeasureOutcome, Pose, TickInputs
from companion.safety import SafetyConfig

CAMERA = CameraModel()
BOX = (300.0, 200.0, 40.0, 30.0)
DT = 0.05


def _fly(found_after_loss: bool, seconds: float = 8.0):
    """Sightings for 1 s, then the tracker's kept box, still in the image, while the vehicle
    flies north at 8 m/s. Returns (ticks' actions, commands, target estimates, last measure)."""
    p = FollowPipeline(CAMERA, FollowConfig(), SafetyConfig(coast_s=1.0, stop_s=2.0, hold_s=6.0), FilterConfig())
    actions, commands, estimates, outcome = [], [], [], None
    north = 0.0
    for i in range(int(seconds / DT)):
        t = i * DT
        moving = t >= 1.0
        north += 8.0 * DT if moving else 0.0
        pose = Pose((north, 0.0, -15.0), 0.0, 0.0, 0.0)
        outcome = p.measure(t, BOX, 0.35, pose, found=found_after_loss or not moving)
        tick = p.tick(TickInputs(t, DT, pose.position_ned, 0.0, True, t))
        actions.append(tick.action)
        commands.append(tick.command)
        estimates.append(tick.target_estimate)
    return actions, commands, estimates, outcome


def test_a_kept_box_does_not_move_the_target_and_the_lost_ladder_runs():
    actions, commands, estimates, outcome = _fly(found_after_loss=False)
    # seven seconds after the last sighting the kept box is not even held in the box filter
    assert outcome == MeasureOutcome(False, None, False)
    # the estimate stays where the target was last seen (the ground filter coasts on ~zero velocity)
    first, last = np.array(estimates[19][:2]), np.array(estimates[-1][:2])
    assert np.linalg.norm(last - first) < 2.0, (first, last)
    assert CMD_HOLD in commands, "two seconds without a sighting must reach the hold rung"


def test_the_same_boxes_taken_as_sightings_would_drag_the_target_with_the_camera():
    """The contrast that shows the flag carries the fix: as sightings, the camera-fixed box makes
    the target run off at the vehicle's speed and keeps it 'measured' for the whole flight."""
    actions, commands, estimates, outcome = _fly(found_after_loss=True)
    assert outcome.ground_accepted
    first, last = np.array(estimates[19][:2]), np.array(estimates[-1][:2])
    assert last[0] - first[0] > 30.0, (first, last)  # ~7 s at 8 m/s
    assert CMD_HOLD not in commands


def test_box_filter_holds_on_kept_boxes_only_while_a_sighting_is_fresh():
    cfg = FilterConfig(max_coast_s=1.0)
    f = BoxFilter(cfg)
    assert not f.update((100, 100, 20, 20), 0.35, 0.0, found=False)  # a kept box never starts a track
    assert not f.initialised
    for k in range(11):
        assert f.update((100 + 5 * k, 100, 20, 20), 0.9, 0.1 * k)
    sighted = f.last_update
    # a kept box at the prediction holds the filter but does not count as a sighting
    predicted = f.box_at(1.2)
    assert f.update(predicted, 0.35, 1.2, found=False)
    assert f.last_update == sighted
    # held: the covariance did not grow the way coasting grows it
    coasting = BoxFilter(cfg)
    for k in range(11):
        coasting.update((100 + 5 * k, 100, 20, 20), 0.9, 0.1 * k)
    coasting.predict_to(1.2)
    assert np.trace(f.kf.P) < np.trace(coasting.kf.P)
    # past max_coast_s since the sighting, a kept box is not fused at all
    state = f.kf.x.copy()
    assert not f.update(f.box_at(2.5), 0.35, 2.5, found=False)
    assert math.isclose(f.last_update, sighted)
    assert np.allclose(f.kf.x[4:], state[4:])  # velocity untouched by the refused box
