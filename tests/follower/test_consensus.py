"""Follower graph, the consensus protocol of Section 5 and the follower's decision."""

import math
from collections.abc import Hashable

import numpy as np
import pytest

from cmas_follower.consensus import AgentState, FollowerConsensus, consensus_rate, follower_decision, team_rates
from cmas_follower.graph import CommunicationGraph, GraphError
from cmas_sim.kinematics import rk4_step

FIG4 = CommunicationGraph.paper_fig4()
F1, F2, F3, F4, F5 = FIG4.followers
PAPER_POSES = np.array([[4.0, 0.0], [0.0, 0.0], [5.0, -1.0], [2.0, -2.0], [-2.0, -2.0]])


# -- graph ----------------------------------------------------------------------------------


def test_fig4_matrices_by_hand():
    W = np.zeros((5, 5))
    W[2, 0] = W[3, 0] = W[4, 1] = 1.0
    np.testing.assert_array_equal(FIG4.W, W)
    np.testing.assert_array_equal(FIG4.D, np.diag([0, 0, 1, 1, 1]))
    np.testing.assert_array_equal(FIG4.L, np.diag([0, 0, 1, 1, 1]) - W)
    np.testing.assert_array_equal(FIG4.M, np.diag([1, 1, 0, 0, 0]))
    np.testing.assert_array_equal(FIG4.L_plus_M, np.eye(5) - W)
    assert FIG4.in_neighbours(F3) == {F1: 1.0} and FIG4.in_neighbours(F1) == {}
    assert FIG4.leader_weight(F2) == 1.0 and FIG4.leader_weight(F5) == 0.0
    assert np.all(np.linalg.eigvals(FIG4.L_plus_M).real > 0)


def test_config_form_matches_the_scenario_and_the_fig4_helper():
    config = {
        "follower_1": {"leader_weight": 1.0},
        "follower_2": {"leader_weight": 1},
        "follower_3": {"neighbours": {"follower_1": 1.0}},
        "follower_4": {"neighbours": {"follower_1": 1.0}, "leader_weight": 0.0},
        "follower_5": {"neighbours": {"follower_2": 1.0}},
    }
    graph = CommunicationGraph.from_config(config)
    assert graph.followers == FIG4.followers
    np.testing.assert_array_equal(graph.L_plus_M, FIG4.L_plus_M)


def test_follower_without_a_path_from_the_leader_is_refused_by_name():
    config = {
        1: {"leader_weight": 1.0},
        2: {"neighbours": {1: 1.0}},
        3: {"neighbours": {4: 1.0}},
        4: {"neighbours": {3: 1.0}},
    }  # 3 <-> 4, cut off
    with pytest.raises(GraphError, match=r"no path from the leader to follower\(s\) \[3, 4\]"):
        CommunicationGraph.from_config(config)
    graph = CommunicationGraph.from_config(config, require_leader_path=False)
    assert graph.unreachable_followers() == [3, 4]
    assert abs(np.linalg.det(graph.L_plus_M)) < 1e-12  # singular, as the check says
    with pytest.raises(GraphError, match=r"\[5\]"):
        CommunicationGraph.from_edges([1, 5], [], {1: 1.0})


def test_reachability_follows_edge_direction():
    # 2 hears 1 and 1 hears the leader: fine. Reversed (1 hears 2), 2 is cut off.
    assert CommunicationGraph.from_edges([1, 2], [(2, 1, 1.0)], {1: 1.0}).followers == (1, 2)
    with pytest.raises(GraphError, match=r"\[2\]"):
        CommunicationGraph.from_edges([1, 2], [(1, 2, 1.0)], {1: 1.0})


@pytest.mark.parametrize(
    "config, message",
    [
        ({"a": {"leader_weight": 1.0}, "b": {"neighbours": {"z": 1.0}}}, "graph.b.neighbours: unknown agent 'z'"),
        ({"a": {"leader_weight": -1.0}}, "graph.a.leader_weight: expected a number >= 0, got -1"),
        (
            {"a": {"leader_weight": 1.0}, "b": {"neighbours": {"a": -0.5}}},
            "graph.b.neighbours.a: expected a number >= 0, got -0.5",
        ),
        ({"a": {"leader_weight": 1.0, "neighbours": {"a": 1.0}}}, "graph.a.neighbours: self loop"),
        (
            {"a": {"leader_wieght": 1.0}},
            "graph.a.leader_wieght: unknown key (did you mean 'leader_weight'?); allowed: leader_weight, neighbours",
        ),
        ({"a": {"leader_weight": float("nan")}}, "graph.a.leader_weight: expected a number >= 0, got nan"),
        ({"a": {"leader_weight": True}}, "graph.a.leader_weight: expected a number >= 0, got True"),
        ({"a": [1.0]}, "graph.a: expected a mapping"),
        ({}, "graph: expected a non-empty mapping"),
        ({True: {"leader_weight": 1.0}}, "follower ids must be integers or strings"),
    ],
)
def test_bad_config_is_refused_naming_the_field(config, message):
    with pytest.raises(GraphError) as caught:
        CommunicationGraph.from_config(config)
    assert message in str(caught.value)


def test_bad_edges_are_refused():
    with pytest.raises(GraphError, match="unknown agent 9"):
        CommunicationGraph.from_edges([1, 2], [(2, 9, 1.0)], {1: 1.0})
    with pytest.raises(GraphError, match="self loop"):
        CommunicationGraph.from_edges([1, 2], [(2, 2, 1.0)], {1: 1.0})
    with pytest.raises(GraphError, match="given twice"):
        CommunicationGraph.from_edges([1, 2], [(2, 1, 1.0), (2, 1, 2.0)], {1: 1.0})
    with pytest.raises(GraphError, match="duplicate id"):
        CommunicationGraph([1, 1], np.zeros((2, 2)), [1, 1])
    with pytest.raises(GraphError, match="unknown follower 7"):
        FIG4.index(7)


# -- local protocol against the global form ----------------------------------------------------


def random_reachable_graph(rng, n):
    """Each follower k > 0 hears a random earlier one; extra random edges; follower 0 hears the
    leader, others sometimes too."""
    edges = [(k, int(rng.integers(0, k)), float(rng.uniform(0.2, 2.0))) for k in range(1, n)]
    taken = {(i, j) for i, j, _ in edges}
    for _ in range(n):
        i, j = (int(v) for v in rng.integers(0, n, size=2))
        if i != j and (i, j) not in taken:
            taken.add((i, j))
            edges.append((i, j, float(rng.uniform(0.2, 2.0))))
    leader = {0: 1.5} | {k: float(rng.uniform(0.1, 1.0)) for k in range(1, n) if rng.random() < 0.3}
    return CommunicationGraph.from_edges(range(n), edges, leader)


@pytest.mark.parametrize("seed", range(5))
def test_local_rates_equal_the_global_form(seed):
    rng = np.random.default_rng(seed)
    graph = random_reachable_graph(rng, 7)
    states = rng.normal(size=(7, 2))  # columns: heading, speed
    leader = rng.normal(size=2)
    global_rates = team_rates(graph.L, graph.M, states, leader)
    for column in range(2):
        np.testing.assert_allclose(
            team_rates(graph.L, np.diag(graph.M), states[:, column], leader[column]), global_rates[:, column]
        )
        for i, agent in enumerate(graph.followers):
            weights = graph.in_neighbours(agent)
            local = consensus_rate(
                states[i, column],
                {j: states[graph.index(j), column] for j in weights},
                weights,
                leader[column],
                graph.leader_weight(agent),
            )
            assert local == pytest.approx(global_rates[i, column], abs=1e-12)


def test_follower_step_uses_both_states_and_matches_the_global_form():
    rng = np.random.default_rng(11)
    headings, speeds = rng.normal(size=5), rng.normal(size=5)
    leader = AgentState(heading=0.7, speed=0.2)
    expected = team_rates(FIG4.L, FIG4.M, np.column_stack([headings, speeds]), [leader.heading, leader.speed])
    for i, agent in enumerate(FIG4.followers):
        follower = FollowerConsensus.from_graph(FIG4, agent, initial_speed=speeds[i])
        heard = {j: (headings[FIG4.index(j)], speeds[FIG4.index(j)]) for j in FIG4.in_neighbours(agent)}
        command = follower.step(headings[i], heard, leader if follower.hears_leader else None, dt=0.02)
        assert command.v == speeds[i]
        assert command.omega == pytest.approx(expected[i, 0])
        assert command.speed_rate == pytest.approx(expected[i, 1])


# -- closed-loop team behaviour ----------------------------------------------------------------


def run_team(graph, leader_heading, leader_speed, duration, dt=0.02, integration="exact", initial_speeds=None):
    """Every follower steps its protocol on its neighbours' last published states and drives
    its unicycle; returns times, headings (n, N), speeds (n, N), positions at the end."""
    n = len(graph.followers)
    followers = [
        FollowerConsensus.from_graph(graph, agent, 0.0 if initial_speeds is None else initial_speeds[i], integration)
        for i, agent in enumerate(graph.followers)
    ]
    poses = np.column_stack([PAPER_POSES[:n], np.full(n, math.pi / 2)])
    steps = int(round(duration / dt))
    headings, speeds, times = np.empty((steps, n)), np.empty((steps, n)), np.arange(steps) * dt
    for k, t in enumerate(times):
        published = {agent: AgentState(poses[i, 2], followers[i].speed) for i, agent in enumerate(graph.followers)}
        leader = AgentState(leader_heading(t), leader_speed(t))
        commands = [
            f.step(poses[i, 2], {j: published[j] for j in f.neighbour_weights}, leader if f.hears_leader else None, dt)
            for i, f in enumerate(followers)
        ]
        headings[k], speeds[k] = poses[:, 2], [c.v for c in commands]
        poses = rk4_step(poses, np.array([c.v for c in commands]), np.array([c.omega for c in commands]), dt)
    return times, headings, speeds


@pytest.mark.parametrize("integration", ["exact", "euler"])
def test_fig4_speeds_converge_to_a_constant_leader_speed(integration):
    times, headings, speeds = run_team(
        FIG4, lambda t: math.pi / 2 + 0.3, lambda t: 0.2, duration=30.0, integration=integration
    )
    assert np.max(np.abs(speeds[-1] - 0.2)) < 1e-6
    assert np.max(np.abs(headings[-1] - (math.pi / 2 + 0.3))) < 1e-6
    # directly pinned followers first, the second hop later: one more integrator in the chain
    gap_at_3s = np.abs(speeds[times.searchsorted(3.0)] - 0.2)
    assert np.max(gap_at_3s[:2]) < np.min(gap_at_3s[2:])


def test_exact_speed_update_is_the_closed_form_solution():
    follower = FollowerConsensus({}, leader_weight=2.0, initial_speed=1.0)
    for _ in range(10):
        follower.step(0.0, {}, (0.0, 0.25), dt=0.1)
    assert follower.speed == pytest.approx(0.25 + 0.75 * math.exp(-2.0 * 1.0), rel=1e-12)


def test_heading_lag_on_a_circle_is_omega_r_times_inverse_L_plus_M_ones():
    omega_r = 0.1  # the paper's circle: 0.2 m/s on 2 m radius
    times, headings, speeds = run_team(FIG4, lambda t: math.pi / 2 + omega_r * t, lambda t: 0.2, duration=40.0)
    lag = (math.pi / 2 + omega_r * times[-1]) - headings[-1]
    expected = omega_r * np.linalg.solve(FIG4.L_plus_M, np.ones(5))
    np.testing.assert_allclose(expected, [0.1, 0.1, 0.2, 0.2, 0.2])
    np.testing.assert_allclose(lag, expected, atol=1e-5)


# -- bad input ------------------------------------------------------------------------------


def test_consensus_rate_refuses_missing_or_foreign_neighbours_and_missing_leader():
    with pytest.raises(ValueError, match=r"no value from neighbour\(s\) \['b'\]"):
        consensus_rate(0.0, {"a": 1.0}, {"a": 1.0, "b": 1.0})
    with pytest.raises(ValueError, match=r"\['c'\] are not neighbours"):
        consensus_rate(0.0, {"a": 1.0, "c": 2.0}, {"a": 1.0})
    with pytest.raises(ValueError, match="leader_value: required"):
        consensus_rate(0.0, {}, {}, None, 1.0)
    assert consensus_rate(1.0, {"a": 3.0}, {"a": 0.5}, leader_value=None) == 1.0


def test_follower_refuses_bad_setup_and_missing_states():
    with pytest.raises(ValueError, match="at least one neighbour or a leader weight"):
        FollowerConsensus({})
    with pytest.raises(ValueError, match="neighbour_weights.a: expected a positive number, got 0"):
        FollowerConsensus({"a": 0.0})
    with pytest.raises(ValueError, match="integration: expected one of exact, euler, got 'rk4'"):
        FollowerConsensus({"a": 1.0}, integration="rk4")
    pinned = FollowerConsensus({}, leader_weight=1.0)
    with pytest.raises(ValueError, match="got no leader state"):
        pinned.step(0.0, {}, None, 0.02)
    with pytest.raises(ValueError, match="leader: expected finite heading and speed"):
        pinned.step(0.0, {}, (float("nan"), 0.2), 0.02)
    with pytest.raises(ValueError, match="dt: expected a positive step"):
        pinned.step(0.0, {}, (0.0, 0.2), 0.0)


def test_follower_decision_statuses():
    consensus = FollowerConsensus({"follower_1": 1.0}, leader_weight=1.0, initial_speed=0.1)
    assert follower_decision(consensus, {}, "leader", 0.0, 0.0, 0.5, 0.02) == (0.0, 0.0, "waiting for follower_1")
    heard = {"follower_1": (0.0, 0.2, 0.2), "leader": (0.0, 0.4, 0.3)}
    v, omega, status = follower_decision(consensus, heard, "leader", 0.02, 0.0, 0.5, 0.02)
    assert status == "ok" and v == pytest.approx(0.1) and omega == pytest.approx(0.2 + 0.4)
    stale = follower_decision(consensus, heard, "leader", 1.0, 0.0, 0.5, 0.02)
    assert stale[:2] == (0.0, 0.0) and stale[2].startswith("stale neighbour follower_1")
    bad = dict(heard, leader=(0.9, math.nan, 0.3))
    assert follower_decision(consensus, bad, "leader", 1.0, 0.0, 0.5, 0.02)[2].startswith("stale")  # follower_1 first
    bad["follower_1"] = (0.99, 0.2, 0.2)
    assert follower_decision(consensus, bad, "leader", 1.0, 0.0, 0.5, 0.02)[2].startswith("bad neighbour data")


def test_a_state_exactly_neighbour_timeout_old_is_still_used_one_ulp_older_is_stale():
    """The rule is "at most neighbour_timeout s old" (a state *older* than the timeout stops the
    follower): age == timeout is fresh, the next float above it stale; the team's batch
    (TeamConsensus.decide, the team offline's) puts the boundary on the same side."""
    from cmas_follower.consensus import OK, STALE, TeamConsensus

    t, timeout = 1.5, 0.5
    at_limit, past_limit = 1.0, float(np.nextafter(1.0, 0.0))
    assert t - at_limit == timeout and t - past_limit > timeout
    consensus = FollowerConsensus({F1: 1.0}, leader_weight=1.0, initial_speed=0.1)
    fresh: dict[Hashable, tuple[float, float, float]] = {F1: (at_limit, 0.2, 0.2), "leader": (at_limit, 0.4, 0.3)}
    v, fresh_omega, status = follower_decision(consensus, fresh, "leader", t, 0.0, timeout, 0.02)
    assert status == "ok" and fresh_omega == pytest.approx(0.2 + 0.4) and v == pytest.approx(0.1)
    for source in (F1, "leader"):
        stale = {**fresh, source: (past_limit, *fresh[source][1:])}
        v, omega, status = follower_decision(
            FollowerConsensus({F1: 1.0}, leader_weight=1.0, initial_speed=0.1), stale, "leader", t, 0.0, timeout, 0.02
        )
        assert (v, omega) == (0.0, 0.0) and status == f"stale neighbour {source} (0.50 s old)", status
    team = TeamConsensus({F3: FollowerConsensus({F1: 1.0}, leader_weight=1.0, initial_speed=0.1)}, "leader", 0.02)
    assert list(team.slot_sources[0]) == [F1, "leader"]
    stamps = np.array([[[at_limit, at_limit]], [[past_limit, at_limit]], [[at_limit, past_limit]]])  # (runs, 1, 2)
    decision = team.decide(
        t,
        np.zeros((3, 1)),
        np.full((3, 1), 0.1),
        np.ones((3, 1, 2), dtype=bool),
        stamps,
        np.broadcast_to([0.2, 0.4], (3, 1, 2)),
        np.broadcast_to([0.2, 0.3], (3, 1, 2)),
        timeout,
    )
    assert decision.status[:, 0].tolist() == [OK, STALE, STALE]
    assert decision.source[:, 0].tolist() == [-1, 0, 1]
    assert decision.omega[0, 0] == fresh_omega and decision.v[1:, 0].tolist() == [0.0, 0.0]
