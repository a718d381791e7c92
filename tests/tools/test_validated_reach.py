"""The validated reach: sampled trajectories (the offline simulator's) never leave its enclosures,
the paper's start is covered, and a start box holding both turning directions is proved not to be."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmas_common.actuators import ActuatorLimits
from cmas_common.resources import share_path
from cmas_leader.convex_law import ConvexController
from cmas_leader.gainfile import load_gainfile
from cmas_leader.trajectories import Circle
from cmas_leader.validated.coverage import diagnose, pose_errors, settling_step
from cmas_leader.validated.invariance import level_set, position_bound, quadratic
from cmas_leader.validated.reach import contains, reach, start_pieces
from cmas_leader.validated.sampled_loop import pose_error_step, sampled_loop
from cmas_tools.analysis.offline import simulate_tracking

BURGER = ActuatorLimits(0.22, 2.84)
PAPER_CIRCLE = Circle(center=(0.0, 0.0), radius=2.0, speed=0.2, direction=1, start_phase=0.0)
PAPER_START = np.array([2.0, 2.0, math.pi / 2])
REFERENCE_AT_0 = np.array([2.0, 0.0, math.pi / 2])


@pytest.fixture(scope="module")
def design():
    gf = load_gainfile(share_path("cmas_leader", "gains/bounded.json"))
    return gf.gain_set(), gf.certificate["Q"], sampled_loop(gf.gain_set(), 0.2, 0.1, 50.0, BURGER)


def _simulated_errors(gains, starts, duration):
    """(starts, instants, 3) errors (e_x, e_y, theta unwrapped) of the offline RK4 runs."""
    out = []
    for pose in starts:
        run = simulate_tracking(ConvexController(gains), PAPER_CIRCLE, pose, duration, limits=BURGER)
        out.append(np.column_stack((run.error[:, 0], run.error[:, 1], run.reference[:, 2] - run.pose[:, 2])))
    return np.array(out)


def _box_samples(centre, half, n, seed):
    corners = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)], dtype=float) * 2 - 1
    unit = np.vstack([corners, np.random.default_rng(seed).uniform(-1, 1, (n, 3))])
    return centre + half * unit


@pytest.mark.parametrize(
    ("start", "half", "steps"),
    [(PAPER_START, 0.001, 120), (np.array([2.0, 0.0, math.pi / 2 + 0.5]), 0.02, 100)],
    ids=["paper-start-1mm-turning", "heading-off-2cm"],
)
def test_sampled_trajectories_never_leave_the_enclosures(design, start, half, steps):
    gains, Q, loop = design
    ls = level_set(Q, 1.0, 0.0)
    result = reach(loop, start_pieces(REFERENCE_AT_0, start - half, start + half, 1), ls.P, 1.0, steps, record=True)
    samples = _box_samples(start, half, 60, seed=4)
    simulated = _simulated_errors(gains, samples, steps / 50.0)  # the offline RK4 simulator's runs
    many = pose_errors(REFERENCE_AT_0, _box_samples(start, half, 2000, seed=5))  # and the float map's
    mapped = [many]
    for _ in range(steps):
        mapped.append(np.column_stack(pose_error_step(loop, *mapped[-1].T)))
    for k, pieces in enumerate(result.history):
        x = np.vstack((simulated[:, k, :], mapped[k]))
        in_set = (quadratic(ls.P, (x[:, 0], x[:, 1], np.sin(x[:, 2]))) <= 1.0 + 1e-9) & (np.cos(x[:, 2]) > 0)
        held = contains(pieces, x) if len(pieces) else np.zeros(len(x), dtype=bool)
        if len(pieces):
            assert not contains(pieces, x + [1.0, 0.0, 0.0]).any()  # the check can say no
        # before its piece entered, a trajectory is in an enclosure; after, in the invariant set
        assert np.all(held | in_set), f"period {k}: {np.flatnonzero(~(held | in_set))[:5]} outside"
        entered_before = result.entry_step[0] >= 0 and k > result.entry_step[0]
        assert not entered_before or np.all(in_set)


def test_the_paper_start_is_covered_within_the_targets(design):
    """Burger limits, the shipped bounded design: in S_1 within 7 s, settled to 5 cm within 60 s."""
    _, Q, loop = design
    ls = level_set(Q, 1.0, 0.0075)
    result = reach(loop, start_pieces(REFERENCE_AT_0, PAPER_START, PAPER_START, 1), ls.P, 1.0, 350)
    assert result.covered
    entry = int(result.entry_step[0])
    settle = entry + settling_step([(1.0, 0.0075)], float(result.entry_value[0]), position_bound(ls), 0.05)
    assert entry / 50 <= 7.0 and settle / 50 <= 60.0
    assert 5.9 <= entry / 50 <= 6.1  # the simulation enters S_1 for good at 6.02 s


def test_a_box_holding_both_turns_is_proved_not_coverable(design):
    _, Q, loop = design
    ls = level_set(Q, 5.0, 0.0)
    text = diagnose(loop, ls, PAPER_START, np.array([0.05, 0.05, 0.05]), REFERENCE_AT_0, 400, samples=200)
    assert "turn different ways" in text and "no horizon covers this box" in text


def test_settling_counts_the_decay_of_each_level():
    # from V = 5 at 0.3 % a period down to 1, then 0.75 % a period down to 0.05^2 / kappa
    kappa = 0.0131
    steps = settling_step([(5.0, 0.003), (1.0, 0.0075)], 5.0, kappa, 0.05)
    first = math.ceil(math.log(1 / 5) / math.log(1 - 0.003))
    value = 5.0 * (1 - 0.003) ** first
    second = math.ceil(math.log((0.0025 / kappa) / value) / math.log(1 - 0.0075))
    assert steps == first + second
