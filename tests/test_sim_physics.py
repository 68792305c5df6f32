"""Multicopter motion: first-order velocity response, limits, attitude from acceleration."""

import math

import numpy as np

from sim_bridge.physics import GRAVITY, Command, Multicopter, VehicleLimits


def _fly(sim, command, seconds, dt=0.01):
    for _ in range(int(seconds / dt)):
        sim.step(dt, command, armed=True)


def test_velocity_follows_first_order_and_respects_limits():
    sim = Multicopter(VehicleLimits(velocity_time_constant_s=0.5, max_horizontal_accel=100.0, max_tilt_rad=1.5))
    sim.state.position_ned[2] = -10.0
    _fly(sim, Command(velocity_ned=np.array([2.0, 0.0, 0.0])), 0.5)
    assert abs(sim.state.velocity_ned[0] - 2.0 * (1 - math.exp(-1))) < 0.05  # one time constant
    _fly(sim, Command(velocity_ned=np.array([50.0, 0.0, -20.0])), 10.0)
    assert abs(np.hypot(*sim.state.velocity_ned[:2]) - 12.0) < 0.05 and abs(sim.state.velocity_ned[2] + 3.0) < 0.05


def test_acceleration_and_tilt_limits_and_consistent_attitude():
    sim = Multicopter(VehicleLimits(max_horizontal_accel=3.0))
    sim.state.position_ned[2] = -10.0
    sim.step(0.01, Command(velocity_ned=np.array([10.0, 0.0, 0.0])), armed=True)
    assert abs(np.hypot(*sim.state.acceleration_ned[:2]) - 3.0) < 1e-6
    assert abs(sim.state.pitch + math.atan2(3.0, GRAVITY)) < 1e-6 and abs(sim.state.roll) < 1e-9  # nose down


def test_yaw_rate_limit_and_body_frame_rotation():
    sim = Multicopter()
    sim.state.position_ned[2] = -10.0
    _fly(sim, Command(yaw_rate=10.0), 2.0)
    assert abs(sim.state.yaw_rate - math.radians(90.0)) < 1e-2 and sim.state.yaw_rate <= math.radians(90.0)
    sim.state.yaw = math.pi / 2  # facing east: "forward" is east
    assert np.allclose(sim.body_to_ned(np.array([1.0, 0.0, 0.0])), [0.0, 1.0, 0.0], atol=1e-12)


def test_ground_contact_and_wind_drift():
    sim = Multicopter()
    _fly(sim, Command(velocity_ned=np.array([0.0, 0.0, 1.0])), 1.0)
    assert sim.state.position_ned[2] == 0.0 and sim.state.on_ground
    windy = Multicopter(VehicleLimits(drag=0.3), wind_ned=(0.0, 5.0, 0.0))
    windy.state.position_ned[2] = -10.0
    _fly(windy, Command(), 5.0)
    assert windy.state.velocity_ned[1] > 0.5  # pushed downwind


def test_disarmed_vehicle_does_not_move():
    sim = Multicopter()
    sim.step(0.1, Command(velocity_ned=np.array([5.0, 0.0, -5.0])), armed=False)
    assert np.allclose(sim.state.position_ned, 0) and np.allclose(sim.state.velocity_ned, 0)
