"""The formation team offline (cmas_tools.analysis.formation_offline): short runs of the issue 22
cases (the full measurements: benchmarks/formation_targets.py, docs/formation.md)."""

import math

import numpy as np
import pytest

from cmas_follower.formation import circle, place_reference
from cmas_follower.graph import CommunicationGraph
from cmas_tools.analysis.formation_offline import (
    FormationSetup,
    circle_start,
    simulate_formation,
    sweep_point,
    sweep_setup,
)

FIG4 = CommunicationGraph.paper_fig4()
PLACES = circle(5, 0.6)


def crossing_start() -> np.ndarray:
    """Each follower starts at the mirror image of its place through the leader: all five must
    cross the middle to get to their places."""
    start = circle_start(PLACES)
    leader = (*start[0], 0.15, 0.075)
    for i, offset in enumerate(PLACES):
        x, y, _, _, _ = place_reference(leader, -offset)
        start[i + 1] = (x, y, start[0, 2])
    return start


def test_five_followers_reach_their_places_and_hold_them():
    run = simulate_formation(FormationSetup(PLACES, FIG4, circle_start(PLACES, seed=1), duration=30.0))
    summary = run.summary()
    assert max(summary["within_5cm_from_s"]) < 15.0
    assert np.max(run.formation_error[-250:]) < 1e-3
    assert np.max(np.abs(run.heading_error[-250:])) < 0.01
    assert np.nanmax(np.abs(run.estimate_error[-1])) < 1e-9  # followers 3-5 hear only followers 1, 2
    assert run.min_distance >= 0.3 and run.collisions == 0


def test_with_late_and_lost_messages_the_team_stays_apart_and_in_formation():
    setup = FormationSetup(PLACES, FIG4, circle_start(PLACES, seed=1), duration=30.0, delay=0.2, loss=0.3, seed=4)
    run = simulate_formation(setup)
    assert run.min_distance >= 0.3 and run.collisions == 0
    assert np.max(run.formation_error[-250:]) < 0.01


@pytest.mark.parametrize("safety", [True, False])
def test_followers_crossing_the_middle(safety):
    run = simulate_formation(FormationSetup(PLACES, FIG4, crossing_start(), duration=15.0, safety=safety))
    if safety:
        assert run.min_distance >= 0.3 and run.collisions == 0
        assert run.filter_changed[:, 1:].any(axis=0).all()  # every follower's filter acted
    else:
        assert run.min_distance < 0.178 and run.collisions > 0


def test_the_series_and_the_closest_pair():
    run = simulate_formation(FormationSetup(PLACES, FIG4, circle_start(PLACES, seed=1), duration=2.0))
    assert run.poses.shape == (101, 6, 3) and run.formation_error.shape == (100, 5)
    d = np.linalg.norm(run.poses[:, :, None, :2] - run.poses[:, None, :, :2], axis=3)
    d[:, np.arange(6), np.arange(6)] = np.inf
    assert run.min_distance == pytest.approx(d.min())
    i, j = run.min_distance_pair
    k = round(run.min_distance_time / 0.02)
    assert d[k, i, j] == pytest.approx(run.min_distance)


def test_bad_setups_are_refused_by_name():
    with pytest.raises(ValueError, match=r"offsets: expected shape \(5, 2\)"):
        FormationSetup(PLACES[:4], FIG4, circle_start(PLACES), duration=1.0)
    with pytest.raises(ValueError, match=r"initial_poses: expected shape \(6, 3\)"):
        FormationSetup(PLACES, FIG4, circle_start(PLACES)[:5], duration=1.0)
    with pytest.raises(ValueError, match="loss: expected a number in 0..0.99"):
        FormationSetup(PLACES, FIG4, circle_start(PLACES), duration=1.0, loss=1.0)
    assert math.isclose(FormationSetup(PLACES, FIG4, circle_start(PLACES), duration=1.0).lap, 2 * math.pi * 2 / 0.15)


def test_a_crossed_start_with_places_assigned_by_proximity_reaches_the_formation():
    """The crossed start: with the places given by proximity at the start (each a short move)
    every follower is within 5 cm of a place before 15 s and stays there; never closer than
    the limit."""
    setup = FormationSetup(PLACES, FIG4, crossing_start(), duration=20.0, assign_places=True)
    run = simulate_formation(setup)
    assert max(run.summary()["within_5cm_from_s"]) < 15.0
    assert np.max(run.formation_error[-100:]) < 1e-3
    assert run.min_distance >= 0.3 and run.collisions == 0
    assert sorted(map(tuple, run.places)) == sorted(map(tuple, PLACES)) and (run.places != PLACES).any()


def test_a_sweep_point_is_a_flat_dict_in_and_scalar_figures_out():
    figures = sweep_point({"duration": 12.0, "seed": 1})
    assert set(figures) == {
        "min_distance_m", "collisions", "formation_rms_m", "time_to_place_s", "heading_error_rad",
        "filter_active", "filter_largest_change", "infeasible_steps", "circulating_steps",
    }  # fmt: skip
    assert all(isinstance(v, (int, float)) for v in figures.values())
    assert figures["min_distance_m"] >= 0.3 and figures["collisions"] == 0 and figures["time_to_place_s"] < 12.0
    setup = sweep_setup({"loss": 0.2, "delay": 0.1, "robots": 8, "min_distance": 0.35, "seed": 3})
    assert (setup.loss, setup.delay, setup.min_distance, len(setup.offsets)) == (0.2, 0.1, 0.35, 8)
    start = setup.initial_poses[:, :2]
    assert np.linalg.norm(start[:, None] - start[None], axis=2)[np.triu_indices(9, 1)].min() >= 0.5
    with pytest.raises(ValueError, match=r"unknown \['los'\]"):
        sweep_setup({"los": 0.1})
