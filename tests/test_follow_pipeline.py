"""The I/O-free follow pipeline: deterministic, and the controller restarts from what was sent."""

import math

import numpy as np

from companion.control import FollowConfig
from companion.filter import FilterConfig
from companion.geometry import CameraModel
from companion.pipeline import FollowPipeline, Pose, TickInputs, setpoint_to_list
from companion.safety import SafetyConfig

CAMERA = CameraModel()
POSE = Pose((0.0, 0.0, -15.0), 0.0, 0.0, 0.0)


def _pipeline(**follow) -> FollowPipeline:
    return FollowPipeline(CAMERA, FollowConfig(**follow), SafetyConfig(), FilterConfig())


def _drive(p: FollowPipeline, script: list[tuple[str, float]]) -> list:
    """('m', t): a measurement of a box far ahead at t; ('t', t): a setpoint tick at t."""
    out, last = [], None
    for kind, t in script:
        if kind == "m":
            p.measure(t, (300.0, 100.0, 40.0, 30.0), 0.9, POSE)
        else:
            o = p.tick(TickInputs(t, 0.05 if last is None else t - last, (0.0, 0.0, -15.0), 0.0, True, t))
            last = t
            out.append(setpoint_to_list(o.setpoint))
    return out


def test_same_inputs_same_setpoints():
    script = [("m", 0.0)] + [(k, 0.05 * i) for i in range(1, 60) for k in ("m", "t")]
    a, b = _drive(_pipeline(), script), _drive(_pipeline(), script)
    assert a == b and any(sp is not None and abs(sp[0]) > 0.1 for sp in a)


def test_after_a_stale_pipeline_the_setpoint_ramps_from_zero():
    cfg = FollowConfig(max_accel=4.0)
    p = _pipeline(max_accel=cfg.max_accel)
    # measurements for 1 s, then no vision for 1.5 s (governor sends zero), then vision again
    script = [("m", 0.05 * i) for i in range(21)] + [("t", 0.05 * i) for i in range(21, 51)]
    zeros = _drive(p, script)
    assert all(sp == [0.0, 0.0, 0.0, 0.0] for sp in zeros[-10:])
    resumed = _drive(p, [("m", 2.55), ("t", 2.56)])
    north, east, down, _ = resumed[0]
    assert math.sqrt(north ** 2 + east ** 2 + down ** 2) <= cfg.max_accel * 0.05 + 1e-9


def test_pose_and_tick_inputs_round_trip_as_dicts():
    assert Pose.from_dict(POSE.to_dict()) == POSE
    x = TickInputs(1.5, 0.05, (1.0, 2.0, -3.0), 0.25, True, None)
    assert TickInputs.from_dict(x.to_dict()) == x
    assert np.isfinite(x.now)
