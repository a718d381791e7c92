"""The MuJoCo Burger team against the unicycle (kinematics.py), and its encoder odometry."""

import math

import numpy as np
import pytest

from cmas_common.actuators import AccelerationLimits
from cmas_sim.burger import Burger
from cmas_sim.kinematics import rk4_step
from cmas_sim.mujoco_robots import MujocoTeam
from cmas_sim.odometry import EncoderOdometry

DT = 0.005  # the simulator's default physics step (200 Hz)


def drive(team: MujocoTeam, v, omega, seconds: float, ramp: float = 0.0) -> np.ndarray:
    """Drive ``team`` and a unicycle with the same commands (ramped up over ``ramp`` s); return
    the unicycle's poses."""
    poses = np.array(team.poses)
    for k in range(round(seconds / DT)):
        scale = min(1.0, (k + 1) * DT / ramp) if ramp > 0 else 1.0
        team.step(np.multiply(v, scale), np.multiply(omega, scale))
        poses = rk4_step(poses, np.multiply(v, scale), np.multiply(omega, scale), DT)
    return poses


def test_straight_line_follows_the_unicycle_within_5_mm():
    team = MujocoTeam(np.array([[0.0, 0.0, 0.0], [1.0, 1.0, math.pi / 2]]), DT)
    expected = drive(team, 0.15, 0.0, 3.0)
    error = team.poses - expected
    assert np.hypot(error[:, 0], error[:, 1]).max() < 0.005  # 0.45 m driven: the start's lag and the tyre
    assert np.abs(error[:, 2]).max() < 1e-3
    np.testing.assert_allclose(team.twist, [[0.15, 0.0]] * 2, atol=2e-3)


def test_turns_follow_the_unicycle_within_5_mm_and_1_percent_of_the_turn():
    team = MujocoTeam(np.array([[0.0, 0.0, 3.0]]), DT)  # a heading past pi: unwrapped through the lap
    expected = drive(team, 0.1, 0.8, 4.0, ramp=0.2)
    error = team.poses - expected
    assert expected[0, 2] > math.pi + 3.0 - 0.1  # the heading went past the wrap
    assert math.hypot(error[0, 0], error[0, 1]) < 0.005
    assert abs(error[0, 2]) < 0.01 * expected[0, 2]
    spin = MujocoTeam(np.zeros((1, 3)), DT)
    expected = drive(spin, 0.0, 1.0, 2.0, ramp=0.2)  # on the spot
    assert math.hypot(*spin.poses[0, :2]) < 0.002
    assert abs(spin.poses[0, 2] - expected[0, 2]) < 0.01 * expected[0, 2]  # the tyre sinks: 0.45 % of r


def test_encoder_odometry_is_the_true_pose_without_slip():
    team = MujocoTeam(np.array([[0.5, -0.5, 1.0]]), DT)
    drive(team, 0.12, -0.6, 3.0, ramp=0.5)
    drift = team.odometry.poses - team.poses
    assert math.hypot(drift[0, 0], drift[0, 1]) < 0.003  # the tyre's 0.15 mm sink: 0.5 % of the path
    assert abs(drift[0, 2]) < 0.005
    np.testing.assert_allclose(team.odometry.twist, team.twist, atol=3e-3)


def test_encoder_odometry_drifts_when_the_wheels_slip():
    team = MujocoTeam(np.zeros((1, 3)), DT, Burger(friction=0.02))  # on ice: the wheels spin
    drive(team, 0.22, 0.0, 1.0)
    assert team.odometry.poses[0, 0] > 0.2  # what the encoders counted
    assert team.poses[0, 0] < 0.12  # what the robot did
    assert team.odometry.twist[0, 0] > team.twist[0, 0] + 0.05


def test_a_hard_turn_slips_the_wheels_and_the_drives_ramp_does_not():
    """Full speed on the tightest turn, from rest, then a stop (the paper mission's start is as
    hard): stepped, the Burger's wheels slip and its odometry's heading is off the truth by about
    10 mrad; ramped at 2.5 m/s² and 3.2 rad/s² (Nav2's velocity smoother), they roll."""
    drift = {}
    for ramped in (False, True):
        team, ramp, applied = MujocoTeam(np.zeros((1, 3)), DT), AccelerationLimits(2.5, 3.2), np.zeros((1, 2))
        for v, omega, seconds in ((0.22, 2.84, 1.0), (0.0, 0.0, 0.5)):
            for _ in range(round(seconds / DT)):
                command = np.array([v]), np.array([omega])
                if ramped:
                    command = ramp.ramp(applied, *command, DT)
                    applied = np.column_stack(command)
                team.step(*command)
        drift[ramped] = abs(team.odometry.poses[0, 2] - team.poses[0, 2])
    assert drift[False] > 0.005, drift  # slipped
    assert drift[True] < 0.001, drift  # rolled


def test_encoder_odometry_integrates_the_wheels_as_a_driver_does():
    r, b = 0.033, 0.16
    odometry = EncoderOdometry(np.zeros((1, 3)), r, b)
    odometry.update([[0.0, 0.0]], 0.1)  # the encoders' zero
    v, omega, dt = 0.2, 1.0, 0.01
    left, right = (v - omega * b / 2) / r, (v + omega * b / 2) / r
    for k in range(1, 101):
        odometry.update([[left * k * dt, right * k * dt]], dt)
    # the arc's chord at the mid-step heading: second order, 4e-6 relative at 0.01 rad a step
    arc = [v / omega * math.sin(1.0), v / omega * (1 - math.cos(1.0)), 1.0]
    np.testing.assert_allclose(odometry.poses[0], arc, rtol=1e-5)
    np.testing.assert_allclose(odometry.twist[0], [v, omega])


def test_refuses_non_finite_commands():
    team = MujocoTeam(np.zeros((2, 3)), DT)
    with pytest.raises(ValueError, match="omega"):
        team.step([0.1, 0.1], [0.0, math.nan])
