"""An operator's new target (FollowPipeline.retarget) moves the ground estimate at once when it
is a different object, and keeps the velocity estimate when it is the same target drawn again.
Before, the estimate stayed on the old target until it aged out and the new one was confirmed."""

import numpy as np

from companion.control import FollowConfig
from companion.filter import FilterConfig
from companion.geometry import CameraModel
from companion.pipeline import FollowPipeline, Pose, TickInputs
from companion.safety import SafetyConfig

CAMERA = CameraModel()
OLD_BOX = (300.0, 200.0, 40.0, 30.0)
NEW_BOX = (60.0, 380.0, 40.0, 30.0)  # another object, far from the old one on the ground
DT = 0.05


def follow_then_retarget(new_box, cfg=FilterConfig(), speed_north=4.0):
    """Two seconds on OLD_BOX held in the image while the vehicle flies north (the target moves
    with it), then the operator's box and one more second on it. Returns the estimate just before
    the retarget, the first estimate after it, the last one, and where the new box lies."""
    p = FollowPipeline(CAMERA, FollowConfig(), SafetyConfig(), cfg)
    north, box, before, first, last, new_point = 0.0, OLD_BOX, None, None, None, None
    for i in range(int(3.0 / DT)):
        t = i * DT
        north += speed_north * DT
        pose = Pose((north, 0.0, -15.0), 0.0, 0.0, 0.0)
        if abs(t - 2.0) < DT / 2:
            p.retarget()
            box = new_box
        outcome = p.measure(t, box, 0.9, pose)
        estimate = np.array(p.tick(TickInputs(t, DT, pose.position_ned, 0.0, True, t)).target_estimate)
        if t < 2.0 - DT / 2:
            before = estimate
        elif first is None:
            first, new_point = estimate, np.array(outcome.ground_point)
        last = estimate
    return before, first, last, new_point


def test_a_different_target_moves_the_estimate_at_once():
    before, first, last, new_point = follow_then_retarget(NEW_BOX)
    assert np.linalg.norm(new_point - before[:2]) > 10.0  # the scene is what the test says
    assert np.linalg.norm(first[:2] - new_point) < 0.5, (first, new_point)
    assert np.linalg.norm(last[:2] - new_point) < 6.0  # and it follows the new target afterwards


def test_without_the_setting_the_old_estimate_stays():
    before, first, _, new_point = follow_then_retarget(NEW_BOX, FilterConfig(retarget_reseeds_ground=False))
    assert np.linalg.norm(first[:2] - new_point) > 10.0
    assert np.linalg.norm(first[:2] - before[:2]) < 1.0


def test_the_same_target_drawn_again_keeps_its_velocity():
    before, first, _, _ = follow_then_retarget(OLD_BOX)
    assert before[2] > 3.0  # the estimate had the target's 4 m/s north
    assert first[2] > 3.0, first  # a re-seed would have zeroed it
    far_before, far_first, _, _ = follow_then_retarget(NEW_BOX)
    assert abs(far_first[2]) < 0.5  # the contrast: a new object starts without velocity
