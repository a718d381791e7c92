"""The interval core of the validated certificates: enclosures hold sampled points, jets enclose
the mean-value slopes, and the exact sampled loop is the offline simulator's loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmas_common.actuators import ActuatorLimits
from cmas_common.resources import share_path
from cmas_leader.convex_law import ConvexController
from cmas_leader.gainfile import load_gains
from cmas_leader.trajectories import Circle
from cmas_leader.validated.interval import Interval, Jet, clip, cos, sin, sqr, sqrt
from cmas_leader.validated.sampled_loop import pose_error_step, sampled_loop, sine_error_step
from cmas_tools.analysis.offline import simulate_tracking

BURGER = ActuatorLimits(0.22, 2.84)
PAPER_CIRCLE = Circle(center=(0.0, 0.0), radius=2.0, speed=0.2, direction=1, start_phase=0.0)


@pytest.fixture(scope="module")
def gains():
    return load_gains(share_path("cmas_leader", "gains/bounded.json"))


def _random_intervals(rng, n, scale):
    a, b = rng.uniform(-scale, scale, (2, n))
    return np.minimum(a, b), np.maximum(a, b)


@pytest.mark.parametrize("function", ["sin", "cos", "sqr", "sqrt", "mul", "div", "clip"])
def test_every_operation_encloses_its_values_on_sampled_points(function):
    rng = np.random.default_rng(1)
    lo, hi = _random_intervals(rng, 4000, 7.0)
    if function == "sqrt":
        lo, hi = np.abs(lo), np.abs(lo) + np.abs(hi)
    box = Interval(lo, hi)
    other = Interval(lo + 8.0, hi + 9.0)  # away from 0, for the division
    ops = {
        "sin": (lambda x: sin(x), lambda p, q: np.sin(p)),
        "cos": (lambda x: cos(x), lambda p, q: np.cos(p)),
        "sqr": (lambda x: sqr(x), lambda p, q: p * p),
        "sqrt": (lambda x: sqrt(x), lambda p, q: np.sqrt(p)),
        "mul": (lambda x: x * other, lambda p, q: p * q),
        "div": (lambda x: x / other, lambda p, q: p / q),
        "clip": (lambda x: clip(x, -0.3, 0.2), lambda p, q: np.clip(p, -0.3, 0.2)),
    }
    enclosed, pointwise = ops[function]
    out = enclosed(box)
    for t in np.linspace(0.0, 1.0, 41):
        p = np.clip(lo + t * (hi - lo), lo, hi)  # the box's own points, not a rounding beyond them
        q = np.clip(other.lo + t * (other.hi - other.lo), other.lo, other.hi)
        assert out.contains(pointwise(p, q)).all()
    assert np.all(out.hi - out.lo >= 0)


def test_trig_reaches_its_extrema_inside_an_interval():
    box = Interval(np.array([-0.1, 3.0, 1.5]), np.array([0.1, 3.3, 1.6]))
    assert cos(box).hi[0] == 1.0 and cos(box).lo[1] == -1.0 and sin(box).hi[2] == 1.0


def test_a_jet_encloses_the_mean_value_slopes(gains):
    """f(x) - f(c) lies in J(X) (x - c) for the loop's one-period map (saturation included)."""
    loop = sampled_loop(gains, 0.2, 0.1, 50.0, BURGER)
    rng = np.random.default_rng(2)
    centre = np.column_stack((rng.uniform(-2, 2, 300), rng.uniform(-1, 1, 300), rng.uniform(-3, 3, 300)))
    radius = np.array([0.05, 0.05, 0.05])
    box = Interval(centre - radius, centre + radius)
    jets = pose_error_step(loop, *Jet.variables(box))
    at_centre = pose_error_step(loop, centre[:, 0], centre[:, 1], centre[:, 2])
    for _ in range(50):
        x = centre + radius * rng.uniform(-1, 1, centre.shape)
        values = pose_error_step(loop, x[:, 0], x[:, 1], x[:, 2])
        for jet, value, c in zip(jets, values, at_centre):
            slope = jet.derivative * Interval(x - centre)
            total = slope[:, 0] + slope[:, 1] + slope[:, 2]
            assert jet.value.contains(value).all()
            # value - c is a difference of two float evaluations (1e-16 each): compare to 1e-12
            assert (Interval(total.lo - 1e-12, total.hi + 1e-12)).contains(value - c).all()


def test_the_exact_sampled_loop_is_the_offline_simulators_loop(gains):
    """The closed-form one-period map, iterated from the paper's start, follows the RK4 run."""
    run = simulate_tracking(ConvexController(gains), PAPER_CIRCLE, (2.0, 2.0, math.pi / 2), 12.0, limits=BURGER)
    loop = sampled_loop(gains, 0.2, 0.1, 50.0, BURGER)
    e = run.error
    state = (np.array([e[0, 0]]), np.array([e[0, 1]]), np.array([math.atan2(e[0, 2], e[0, 3])]))
    path = []
    for _ in range(len(e) - 1):
        state = pose_error_step(loop, *state)
        path.append([state[0][0], state[1][0], math.sin(state[2][0])])
    assert np.abs(np.array(path) - e[1:, :3]).max() < 1e-9


def test_the_sine_form_is_the_angle_form_on_its_branch(gains):
    loop = sampled_loop(gains, 0.2, 0.1, 50.0, BURGER)
    rng = np.random.default_rng(3)
    x, y, theta = rng.uniform(-0.2, 0.2, 500), rng.uniform(-0.2, 0.2, 500), rng.uniform(-1.2, 1.2, 500)
    nx, ny, nt = pose_error_step(loop, x, y, theta)
    sx, sy, ss, sc = sine_error_step(loop, x, y, np.sin(theta))
    assert np.allclose([sx, sy, ss, sc], [nx, ny, np.sin(nt), np.cos(nt)], atol=1e-14)


def test_full_model_gains_are_refused_and_a_long_turn_is_no_enclosure(gains):
    repaired = load_gains(share_path("cmas_leader", "gains/paper-appendix.json"))
    with pytest.raises(ValueError, match="8 distinct vertices"):
        sampled_loop(repaired, 0.2, 0.1, 50.0, BURGER)
    # without an omega limit, a turn of more than 1 rad in a period leaves the chord series' range
    loop = sampled_loop(gains, 0.2, 0.1, 50.0, ActuatorLimits(0.22, None))
    box = Interval(
        np.array([[-0.1, -12.0, -0.1], [-0.01, -0.01, -0.01]]), np.array([[0.1, -11.0, 0.1], [0.01, 0.01, 0.01]])
    )
    far, near = (pose_error_step(loop, *Jet.variables(box[k : k + 1])) for k in range(2))
    assert not np.isfinite(far[0].value.hi).all() and np.isfinite(near[0].value.hi).all()
