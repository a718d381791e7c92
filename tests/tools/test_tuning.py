"""Tuning the Kanayama baseline (cmas_tools.analysis.tuning): within the budget, better than the
default at the same peak input, and the shipped scenarios' tuned gains."""

from dataclasses import replace

import numpy as np
import pytest

from cmas_common.actuators import ActuatorLimits
from cmas_leader.kanayama import KanayamaController
from cmas_tools.analysis.tuning import Budget, Evaluation, Mission, evaluate, tune_kanayama
from cmas_tools.scenario import load_scenario

DEFAULT = {"kx": 1.0, "ky": 25.0, "ktheta": 10.0}
BURGER = ActuatorLimits(0.22, 2.84)


@pytest.fixture(scope="module")
def paper():
    """The paper's mission, its first 20 s: the peaks are at the start (the 2 m error), so the
    budget is the lap's; the whole lap is 7x slower to simulate and is checked below with the
    shipped gains."""
    return replace(Mission.from_scenario(load_scenario("paper")), duration=20.0)


def test_the_tuned_kanayama_beats_the_default_at_the_same_peak_input(paper):
    """The procedure on a small grid (kx fixed at the default's: the start's e_x of 2 m makes
    peak |v| = 2 kx - v_r, the budget's binding input) and a short compass search."""
    default = evaluate(KanayamaController(**DEFAULT), paper)
    budget = Budget.of(default)
    result = tune_kanayama(paper, budget, grid=((1.0,), (4.0, 25.0), (2.0, 10.0)), refine_evaluations=4)
    e = result.evaluation
    assert e.peak_v <= budget.v and e.peak_omega <= budget.omega  # the same peak input, at most
    assert e.rms < 0.97 * default.rms, (result.gains, e.rms, default.rms)
    assert result.gains != DEFAULT
    # the answer is the best evaluated point within the budget, and every point was evaluated afresh
    within = [p for p in result.points if budget.excess(p[1]) == 0]
    assert e.rms == min(p[1].rms for p in within)
    again = evaluate(KanayamaController(**result.gains), paper)
    assert again == e


def test_a_budget_where_omega_binds_refuses_the_lower_rms_that_turns_too_fast(paper):
    """Every point of the grid has the same peak |v| (2 kx - v_r at the start), so only peak |omega|
    can rule one out: (1, 100, 10) has the least RMS of the grid at about 30 rad/s, (1, 4, 2) is
    next at about 0.25; at 1 rad/s the answer is (1, 4, 2), and the refinement stays within 1 rad/s."""
    mission = replace(paper, duration=10.0)
    budget = Budget(v=2.0, omega=1.0)
    grid = ((1.0,), (4.0, 100.0), (2.0, 10.0))
    result = tune_kanayama(mission, budget, grid=grid, refine_evaluations=0)
    fastest = min(result.points, key=lambda p: p[1].rms)
    assert fastest[0] == {"kx": 1.0, "ky": 100.0, "ktheta": 10.0}, "the case under test: the best RMS turns too fast"
    assert fastest[1].peak_v <= budget.v < fastest[1].peak_omega, "within the v budget: omega alone binds"
    assert budget.excess(fastest[1]) == pytest.approx(fastest[1].peak_omega / budget.omega - 1.0)
    assert result.gains == {"kx": 1.0, "ky": 4.0, "ktheta": 2.0}
    assert result.evaluation.peak_omega <= budget.omega and result.evaluation.rms > fastest[1].rms
    refined = tune_kanayama(mission, budget, grid=grid, refine_evaluations=6)
    assert refined.evaluation.peak_omega <= budget.omega and refined.evaluation.peak_v <= budget.v
    assert refined.evaluation.rms <= result.evaluation.rms


def test_the_budget_weighs_each_input_against_its_own_bound():
    def peaks(v: float, omega: float) -> Evaluation:
        return Evaluation(0.1, 0.1, 0.0, 0.0, v, omega, v, omega, 1.0, None)

    budget = Budget(v=0.5, omega=2.0)
    assert budget.excess(peaks(0.5, 2.0)) == 0.0, "at the budget is within it"
    assert budget.excess(peaks(0.4, 3.0)) == pytest.approx(0.5), "omega over by half, v within"
    assert budget.excess(peaks(0.75, 1.0)) == pytest.approx(0.5), "v over by half, omega within"
    assert budget.excess(peaks(0.75, 4.0)) == pytest.approx(1.0), "the larger of the two"
    of = Budget.of(peaks(0.3, 7.0))
    assert of.v == pytest.approx(0.3) and of.omega == pytest.approx(7.0) and of.excess(peaks(0.3, 7.0)) == 0.0


def test_no_point_within_the_budget_is_an_error(paper):
    with pytest.raises(ValueError, match="no grid point"):
        tune_kanayama(paper, Budget(0.01, 0.01), grid=((1.0,), (25.0,), (10.0,)), refine_evaluations=0)


def test_the_budget_counts_what_is_sent():
    b = Budget(1.0, 3.0)
    e = evaluate(KanayamaController(**DEFAULT), Mission.from_scenario(load_scenario("paper"), limits=BURGER))
    assert e.peak_v <= 0.22 + 1e-12 and e.peak_omega <= 2.84 + 1e-12 and e.peak_v_raw > 0.22
    assert b.excess(e) == 0.0
    assert Budget(0.11, 2.84).excess(e) == pytest.approx(1.0)


@pytest.mark.parametrize("name", ["paper", "paper-limited"])
def test_the_shipped_tuned_gains_beat_the_default_within_their_budget(name):
    """paper.yaml's gains were tuned at the peaks of its convex design (repaired.json),
    paper-limited.yaml's under the Burger's limits (benchmarks/tune_kanayama.py)."""
    scenario = load_scenario(name)
    assert set(scenario.leader.kanayama) == {"kx", "ky", "ktheta"}
    mission = Mission.from_scenario(scenario)
    tuned = evaluate(KanayamaController(**scenario.leader.kanayama), mission)
    default = evaluate(KanayamaController(**DEFAULT), mission)
    if name == "paper":
        convex, _ = scenario.leader_law(scenario.duration, controller="convex")
        budget = Budget.of(evaluate(convex, mission))
    else:
        budget = Budget(scenario.v_max, scenario.omega_max)  # what either can send
        assert budget.excess(default) == 0.0
    assert budget.excess(tuned) == 0.0
    assert tuned.rms < default.rms
    assert np.isfinite(tuned.rms_second_half) and tuned.rms_second_half < 1e-3
