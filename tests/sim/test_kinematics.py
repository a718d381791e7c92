"""Unicycle kinematics: RK4 against the closed-form arc, unwrapped heading, saturation."""

import math

import numpy as np
import pytest

from cmas_common.actuators import AccelerationLimits, ActuatorLimits
from cmas_sim.kinematics import rk4_step, unicycle_rhs


def exact_arc(pose, v, omega, t):
    """Closed-form pose after driving (v, omega) for t from pose (omega may be 0)."""
    x, y, phi = pose
    if omega == 0.0:
        return np.array([x + v * t * math.cos(phi), y + v * t * math.sin(phi), phi])
    return np.array(
        [
            x + v / omega * (math.sin(phi + omega * t) - math.sin(phi)),
            y - v / omega * (math.cos(phi + omega * t) - math.cos(phi)),
            phi + omega * t,
        ]
    )


def test_rhs_is_equation_4():
    rate = unicycle_rhs(np.array([1.0, 2.0, math.pi / 3]), 0.5, -0.2)
    np.testing.assert_allclose(rate, [0.5 * math.cos(math.pi / 3), 0.5 * math.sin(math.pi / 3), -0.2])


def test_rk4_matches_constant_turn_arc_for_a_team_of_robots():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, -1.0, 2.0], [2.0, 2.0, math.pi / 2], [-3.0, 0.5, -1.0]])
    v = np.array([0.2, 0.5, 1.0, 0.3])
    omega = np.array([0.1, -1.5, 3.0, 0.0])
    dt, steps = 0.005, 2000  # 10 s
    final = rk4_step(poses, v, omega, dt, steps=steps)
    expected = np.array([exact_arc(p, vi, wi, dt * steps) for p, vi, wi in zip(poses, v, omega)])
    np.testing.assert_allclose(final, expected, atol=1e-9)


def test_rk4_error_is_fourth_order():
    pose, v, omega, t_end = np.array([0.0, 0.0, 0.3]), 1.0, 2.0, 2.0
    exact = exact_arc(pose, v, omega, t_end)
    errors = [np.max(np.abs(rk4_step(pose, v, omega, t_end / n, steps=n) - exact)) for n in (20, 40)]
    assert 12.0 < errors[0] / errors[1] < 20.0  # 2**4 = 16


def test_heading_is_never_wrapped():
    pose = rk4_step(np.array([0.0, 0.0, 3.0]), 0.2, 1.0, 0.01, steps=1000)  # +10 rad
    assert pose[2] == pytest.approx(13.0)
    single_steps = np.array([0.0, 0.0, 3.0])
    for _ in range(100):
        single_steps = rk4_step(single_steps, 0.2, 1.0, 0.1)
    np.testing.assert_allclose(single_steps, pose, atol=1e-9)


def test_rk4_does_not_modify_its_input():
    pose = np.array([[0.0, 0.0, 0.0]])
    rk4_step(pose, 1.0, 1.0, 0.1)
    assert np.all(pose == 0.0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(v=np.array([0.1, np.nan]), omega=0.0, dt=0.01), "v: non-finite value for robot(s) [1]"),
        (dict(v=0.1, omega=np.inf, dt=0.01), "omega: non-finite"),
        (dict(v=0.1, omega=0.0, dt=0.0), "dt: expected a positive finite step"),
        (dict(v=0.1, omega=0.0, dt=float("nan")), "dt: expected a positive finite step"),
        (dict(v=0.1, omega=0.0, dt=0.01, steps=0), "steps: expected a positive integer"),
    ],
)
def test_rk4_refuses_bad_input(kwargs, message):
    with pytest.raises(ValueError) as caught:
        rk4_step(np.zeros((2, 3)), **kwargs)
    assert message in str(caught.value)


def test_rk4_refuses_non_finite_pose_and_bad_shape():
    with pytest.raises(ValueError, match=r"pose: non-finite value for robot\(s\) \[0\]"):
        rk4_step(np.array([[np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]]), 0.1, 0.1, 0.01)
    with pytest.raises(ValueError, match="pose: expected shape"):
        rk4_step(np.zeros(2), 0.1, 0.1, 0.01)


def test_saturate_clips_each_input_symmetrically():
    burger = ActuatorLimits(0.22, 2.84)
    assert burger.limited
    assert burger.saturate(0.5, -5.0) == (0.22, -2.84)
    assert burger.saturate(-0.1, 1.0) == (-0.1, 1.0)
    v, omega = burger.saturate(np.array([-1.0, 0.0, 1.0]), np.array([3.0, -3.0, 0.1]))
    np.testing.assert_allclose(v, [-0.22, 0.0, 0.22])
    np.testing.assert_allclose(omega, [2.84, -2.84, 0.1])


def test_no_limit_means_no_clipping():
    for free in (ActuatorLimits(), ActuatorLimits(math.inf, None)):
        assert not free.limited
        assert free.saturate(50.0, -80.0) == (50.0, -80.0)
    only_v = ActuatorLimits(v_max=0.3)
    assert only_v.limited and only_v.saturate(1.0, 99.0) == (0.3, 99.0)


@pytest.mark.parametrize("bounds", [(0.0, 1.0), (-0.2, 1.0), (0.2, float("nan")), (True, 1.0), ("fast", 1.0)])
def test_bad_limits_are_refused(bounds):
    with pytest.raises(ValueError, match="expected a positive number"):
        ActuatorLimits(*bounds)


def test_saturate_refuses_non_finite_commands():
    with pytest.raises(ValueError, match="v: non-finite"):
        ActuatorLimits(0.22, 2.84).saturate(float("nan"), 0.0)


def test_the_drive_ramps_towards_the_command_at_its_limits():
    drive = AccelerationLimits(2.5, 3.2)
    applied = np.array([[0.0, 0.0], [0.2, 1.0], [0.1, -0.5]])
    v, omega = drive.ramp(applied, np.array([1.0, 0.0, 0.1]), np.array([2.84, -2.84, -0.5]), 0.01)
    np.testing.assert_allclose(v, [0.025, 0.175, 0.1])  # speeding up, slowing down, there
    np.testing.assert_allclose(omega, [0.032, 0.968, -0.5])
    only_v = AccelerationLimits(v_accel_max=1.0)
    assert only_v.limited and not AccelerationLimits().limited and not AccelerationLimits(math.inf, None).limited
    v, omega = only_v.ramp(applied, np.array([1.0, 1.0, 1.0]), np.array([9.0, 9.0, 9.0]), 0.1)
    np.testing.assert_allclose(v, [0.1, 0.3, 0.2])
    np.testing.assert_allclose(omega, [9.0, 9.0, 9.0])  # no limit on the turn rate


def test_the_drive_refuses_bad_limits_and_non_finite_commands():
    with pytest.raises(ValueError, match="v_accel_max: expected a positive number"):
        AccelerationLimits(-1.0, 3.2)
    assert AccelerationLimits.from_parameters(0.0, 3.2) == AccelerationLimits(None, 3.2)
    with pytest.raises(ValueError, match="omega: non-finite"):
        AccelerationLimits(2.5, 3.2).ramp(np.zeros((1, 2)), np.array([0.1]), np.array([math.nan]), 0.01)
