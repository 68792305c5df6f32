"""World and camera: deterministic rendering, correct geometry, occlusion and visibility."""

import math

import numpy as np
import pytest

from sim_bridge.camera import Camera, CameraConfig, Pose
from sim_bridge.world import PATTERNS, World, WorldConfig


@pytest.fixture(scope="module")
def world():
    return World.build(WorldConfig(seed=5, trees=0, bridge=False, distractors=0, lighting_change=False))


def _above(world, t, altitude=30.0, back=0.0):
    s = world.target.state(t)
    return Pose(t, np.array([s[0] - back, s[1], -altitude]), yaw=0.0)


def test_nadir_camera_sees_the_target_at_the_image_centre(world):
    cam = Camera(world, CameraConfig(mount_pitch_deg=-90.0, noise_sigma=0.0, motion_blur=False))
    frame = cam.render(_above(world, 12.0))
    x, y, w, h = frame.truth.box
    assert abs(x + w / 2 - 320) < 2 and abs(y + h / 2 - 240) < 2
    # a 4.5 m car at 30 m with f = 320 / tan(40 deg): about 4.5 * 381 / 30 = 57 px along its long axis
    assert 40 < max(w, h) < 75 and frame.truth.visibility > 0.99 and frame.truth.in_view


def test_rendering_is_deterministic_and_changes_with_time(world):
    a = Camera(world, CameraConfig(), seed=1).render(_above(world, 20.0, back=20))
    b = Camera(world, CameraConfig(), seed=1).render(_above(world, 20.0, back=20))
    c = Camera(world, CameraConfig(), seed=1).render(_above(world, 21.0, back=20))
    assert np.array_equal(a.image, b.image) and a.truth.box == b.truth.box
    assert not np.array_equal(a.image, c.image)


def test_target_behind_or_outside_the_view_has_no_box(world):
    cam = Camera(world, CameraConfig(mount_pitch_deg=-30.0))
    s = world.target.state(15.0)
    away = Pose(15.0, np.array([s[0] + 60.0, s[1], -10.0]), yaw=0.0)  # target behind the camera
    truth = cam.render(away).truth
    assert truth.box is None and not truth.in_view and truth.visibility == 0.0


def test_occluders_hide_part_of_the_target():
    base = dict(seed=6, distractors=0, lighting_change=False)
    clear = World.build(WorldConfig(**base, trees=0, bridge=False))
    t = 10.0
    s = clear.target.state(t)
    treed = World.build(WorldConfig(**base, trees=0, bridge=False))
    from sim_bridge.world import Tree

    treed.trees.append(Tree(float(s[0]), float(s[1]) + 1.0, 6.0, 2.0, (30, 80, 30)))
    pose = Pose(t, np.array([s[0], s[1], -30.0]), yaw=0.0)
    cfg = CameraConfig(mount_pitch_deg=-90.0, noise_sigma=0.0)
    full = Camera(clear, cfg).render(pose).truth
    part = Camera(treed, cfg).render(pose).truth
    assert full.visibility > 0.99 and 0.0 < part.visibility < 0.9


def test_sky_above_the_horizon_and_gimbal_ignores_roll(world):
    cam = Camera(world, CameraConfig(mount_pitch_deg=0.0, noise_sigma=0.0, motion_blur=False))
    frame = cam.render(Pose(5.0, np.array([0.0, 0.0, -10.0]), yaw=0.0))
    assert np.abs(frame.image[10].astype(int) - (170, 200, 235)).max() < 3  # top rows: sky
    assert np.abs(frame.image[470].astype(int) - (170, 200, 235)).max() > 20  # bottom rows: ground
    level = Camera(world, CameraConfig(gimbal=True)).camera_rotation(Pose(0, np.zeros(3), roll=0.3, pitch=0.2))
    flat = Camera(world, CameraConfig(gimbal=True)).camera_rotation(Pose(0, np.zeros(3)))
    assert np.allclose(level, flat)
    fixed = Camera(world, CameraConfig(gimbal=False)).camera_rotation(Pose(0, np.zeros(3), roll=0.3))
    assert not np.allclose(fixed, flat)


@pytest.mark.parametrize("pattern", PATTERNS)
def test_target_patterns_respect_the_speed_limit_and_stay_near(pattern):
    w = World.build(WorldConfig(seed=2, pattern=pattern, duration_s=120, max_speed=12.0, cruise_speed=8.0, trees=0))
    traj = w.target.trajectory
    speeds = np.hypot(traj[:, 3], traj[:, 4])
    assert speeds.max() <= 12.0 + 1e-9 and np.hypot(traj[:, 0], traj[:, 1]).max() < 200
    if pattern == "stop-and-go":
        assert (speeds < 0.2).mean() > 0.05
    if pattern == "turns":
        assert np.ptp(np.unwrap(traj[:, 2])) > math.pi / 2


def test_bad_world_settings_are_refused():
    with pytest.raises(ValueError, match="pattern"):
        WorldConfig(pattern="zigzag")
    with pytest.raises(ValueError, match="max_speed"):
        WorldConfig(max_speed=100)


def test_truth_alone_equals_the_rendered_truth():
    """`Camera.truth` (what training annotations use) is the render's truth field for field, with
    trees, a bridge and distractors in view, partly occluded and out-of-frame targets included."""
    world = World.build(WorldConfig(seed=11, trees=60, bridge=True, distractors=3, ground_px=512))
    cam = Camera(world, CameraConfig(width=320, height=240, mount_pitch_deg=-40.0), seed=3)
    seen = {"occluded": 0, "none": 0, "distractors": 0}
    for i in range(120):
        t = 2.0 + i * 0.5
        s = world.target.state(t)
        yaw = 1.0 * math.sin(0.1 * i)  # swings the target across and out of the frame
        pose = Pose(t, np.array([s[0] - 25.0, s[1] + 3.0 * math.cos(0.2 * i), -18.0]), yaw=yaw)
        rendered = cam.render(pose).truth
        alone = cam.truth(pose)
        assert alone == rendered, f"frame {i}"
        seen["occluded"] += rendered.box is not None and rendered.visibility < 0.95
        seen["none"] += rendered.box is None
        seen["distractors"] += len(rendered.distractor_boxes) > 0
    assert all(v > 0 for v in seen.values()), seen  # the poses covered every case
