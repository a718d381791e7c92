"""Switching topologies (issue 12): cmas_follower.topology's schedule of graphs, its checks (each
graph valid alone, or jointly connected over every window), a follower's view of it as ROS
parameters, and the consensus' weight change that keeps the speed state."""

from __future__ import annotations

import math

import pytest

from cmas_common.fields import FieldError, Fields
from cmas_follower.consensus import FollowerConsensus, follower_decision
from cmas_follower.graph import CommunicationGraph, GraphError
from cmas_follower.topology import FollowerSchedule, GraphSchedule

FIG4 = CommunicationGraph.paper_fig4()
F1, F2, F3, F4, F5 = FIG4.followers

#: The Fig. 4 graph with follower_3 moved from follower_1 to follower_2: also valid alone.
MOVED = {
    F1: {"leader_weight": 1.0},
    F2: {"leader_weight": 1.0},
    F3: {"neighbours": {F2: 1.0}},
    F4: {"neighbours": {F1: 1.0}},
    F5: {"neighbours": {F2: 1.0}},
}
FIG4_CONFIG = {f: {"leader_weight": FIG4.leader_weight(f), "neighbours": FIG4.in_neighbours(f)} for f in FIG4.followers}
#: Two graphs neither of which is connected alone; their union is Fig. 4.
A = {F1: {"leader_weight": 1.0}, F2: {}, F3: {"neighbours": {F1: 1.0}}, F4: {}, F5: {"neighbours": {F2: 1.0}}}
B = {F1: {}, F2: {"leader_weight": 1.0}, F3: {}, F4: {"neighbours": {F1: 1.0}}, F5: {"neighbours": {F2: 1.0}}}


def graph(config: dict) -> CommunicationGraph:
    return CommunicationGraph.from_config(config, require_leader_path=False)


def alternating(until: int = 10) -> list[tuple[float, CommunicationGraph]]:
    """B, A, B, ... at 1, 2, 3, ... s (A is the graph from t = 0)."""
    return [(float(k), graph(B if k % 2 else A)) for k in range(1, until)]


# -- the graph in force --------------------------------------------------------------------------------
def test_active_gives_the_graph_in_force_at_and_around_each_switch():
    moved, back = graph(MOVED), FIG4
    schedule = GraphSchedule(FIG4, [(4.0, moved), (8.0, back)], duration=10.0)
    cases = [(-1.0, 0), (0.0, 0), (3.98, 0), (4.0 - 1e-6, 0), (4.0 - 1e-12, 1), (4.0, 1), (4.02, 1)]
    cases += [(7.999, 1), (8.0, 2), (9.98, 2), (100.0, 2)]
    for t, k in cases:
        assert schedule.index(t) == k, t
        assert schedule.active(t) is schedule.graphs[k]
    assert schedule.active(5.0).in_neighbours(F3) == {F2: 1.0} and schedule.active(3.0).in_neighbours(F3) == {F1: 1.0}
    view = schedule.follower(F3)
    assert [view.index(t) for t, _ in cases] == [k for _, k in cases], "a follower's view switches with the schedule"
    assert view.weights(1) == ({F2: 1.0}, 0.0) and view.weights(2) == ({F1: 1.0}, 0.0)


def test_each_connected_schedule_is_accepted_and_stated_with_the_union_of_sources():
    schedule = GraphSchedule(FIG4, [(4.0, graph(MOVED)), (8.0, FIG4)], duration=10.0)
    assert schedule.each_connected and schedule.window is None
    assert schedule.describe() == "graph schedule: 3 graphs (from 0, 4, 8 s), each connected"
    assert schedule.sources_of(F3) == [F1, F2], "subscribes once to every source of some graph"
    assert schedule.sources_of(F1) == ["leader"]
    edges = schedule.edges()
    assert (F2, F3) in edges and (F1, F3) in edges and len(edges) == len(set(edges)) == 6


def test_a_jointly_connected_schedule_is_accepted_and_stated():
    schedule = GraphSchedule(graph(A), alternating(), window=2.0, duration=10.0)
    assert not schedule.each_connected
    assert schedule.describe().startswith(
        "graph schedule: 10 graphs (from 0, 1, 2, ..., 8, 9 s), jointly connected over every 2 s window "
        "(10 of them not connected alone"
    )
    windows = schedule.windows()
    assert [w[0] for w in windows] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], "windows that fit the mission"
    assert all(len(members) == 2 for _, _, members in windows), "a graph starting at a window's end is not counted"
    assert schedule.union([0, 1]).unreachable_followers() == []
    assert schedule.sources_of(F4) == [F1]


def test_a_schedule_whose_window_misses_a_follower_is_refused_naming_the_window():
    with pytest.raises(GraphError) as error:
        GraphSchedule(graph(A), alternating(), window=1.0, duration=10.0)
    assert str(error.value) == (
        "graph_schedule.window: over [0, 1) s the union of the graphs in force (followers (from 0 s)) leaves "
        "follower(s) ['follower_2', 'follower_4', 'follower_5'] without a path from the leader: the schedule is "
        "not jointly connected over every 1 s window"
    )
    # jointly connected until 5 s, then follower_4 is cut off for good (A from 4 s cuts it off too)
    entries = alternating(5) + [(5.0, graph(dict(MOVED, **{F4: {}})))]
    named = r"over \[4, 6\) s .*\(graph_schedule.graphs\[3\] \(from 4 s\), graph_schedule.graphs\[4\] \(from 5 s\)\) "
    with pytest.raises(GraphError, match=named + r"leaves follower\(s\) \['follower_4'\]"):
        GraphSchedule(graph(A), entries, window=2.0, duration=10.0)
    # over a mission that ends before that window is whole, the last window checked is [3, 5): accepted;
    # a run longer than that mission is checked again
    short = GraphSchedule(graph(A), entries, window=2.0, duration=5.5)
    assert short.windows()[-1] == (3.0, 5.0, [3, 4])
    with pytest.raises(GraphError, match=named):
        short.check_joint(10.0)


def test_a_mission_shorter_than_the_window_is_checked_as_one_window_over_the_whole_mission():
    """D < w: no window fits the mission, so the one checked is [0, D), with every graph starting
    in it; a union that misses a follower there is refused, not waved through."""
    fits = GraphSchedule(graph(A), [(1.0, graph(B))], window=5.0, duration=3.0)
    assert fits.windows() == [(0.0, 3.0, [0, 1])], "the whole mission, not [0, 5)"
    only_a = [(1.0, graph(A)), (2.0, graph(A))]
    with pytest.raises(GraphError) as error:
        GraphSchedule(graph(A), only_a, window=5.0, duration=3.0)
    assert str(error.value).startswith(
        "graph_schedule.window: over [0, 3) s the union of the graphs in force (followers (from 0 s), "
        "graph_schedule.graphs[0] (from 1 s), graph_schedule.graphs[1] (from 2 s)) leaves follower(s) "
        "['follower_2', 'follower_4', 'follower_5'] without a path from the leader"
    )
    # from a scenario's section, as the scenario's validation builds it
    with pytest.raises(FieldError, match=r"^x\.yaml: graph_schedule\.window: over \[0, 3\) s "):
        GraphSchedule.from_fields(
            section([{"at": 1.0, "followers": A}, {"at": 2.0, "followers": A}], window=5.0),
            graph(A),
            duration=3.0,
            period=0.02,
        )
    # a run longer than that mission: B alone from 1 s on is not jointly connected over [1, 6)
    with pytest.raises(GraphError, match=r"over \[1, 6\) s .*\(graph_schedule.graphs\[0\] \(from 1 s\)\) leaves"):
        fits.check_joint(20.0)


def test_a_graph_in_force_just_under_a_control_period_is_refused_one_period_is_not():
    """At 0.02 s a graph in force for 0.015 s (4.0 -> 4.015) could fall between two decisions;
    one whole period (4.0 -> 4.02, 0.0199999999999996 s in floats) is enough."""
    with pytest.raises(GraphError) as error:
        GraphSchedule(FIG4, [(4.0, graph(MOVED)), (4.015, FIG4)], duration=10.0, period=0.02)
    assert str(error.value) == (
        "graph_schedule.graphs[1].at: expected at least one control period (0.02 s) after "
        "graph_schedule.graphs[0].at = 4 s, got 4.015 s: a graph in force for less could be applied by no decision"
    )
    with pytest.raises(
        GraphError, match=r"^graph_schedule.graphs\[0\].at: expected at least one control period .* t = 0"
    ):
        GraphSchedule(FIG4, [(0.015, graph(MOVED))], duration=10.0, period=0.02)
    assert 4.02 - 4.0 < 0.02
    accepted = GraphSchedule(FIG4, [(4.0, graph(MOVED)), (4.02, FIG4)], duration=10.0, period=0.02)
    assert accepted.index(4.0) == 1 and accepted.index(4.02) == 2
    assert GraphSchedule(FIG4, [(0.02, graph(MOVED))], duration=10.0, period=0.02).index(0.02) == 1
    with pytest.raises(FieldError, match=r"graphs\[1\].at: expected at least one control period \(0.02 s\)"):
        GraphSchedule.from_fields(
            section([{"at": 4.0, "followers": MOVED}, {"at": 4.015, "followers": FIG4_CONFIG}]),
            FIG4,
            duration=10.0,
            period=0.02,
        )


def test_without_a_window_every_graph_must_be_valid_alone_and_is_named():
    with pytest.raises(GraphError, match=r"^followers: no path from the leader to follower\(s\) \['follower_2'"):
        GraphSchedule(graph(A), alternating(), duration=10.0)
    with pytest.raises(GraphError, match=r"^graph_schedule.graphs\[1\]: no path .*\['follower_3'\].*give graph_sch"):
        GraphSchedule(FIG4, [(4.0, graph(MOVED)), (6.0, graph(dict(MOVED, **{F3: {}})))], duration=10.0)


# -- bad schedules ------------------------------------------------------------------------------------------
def section(graphs, **extra) -> Fields:
    return Fields("x.yaml", "graph_schedule", {"graphs": graphs, **extra})


BAD = {
    "times not increasing": (
        [{"at": 4.0, "followers": MOVED}, {"at": 3.0, "followers": MOVED}],
        {},
        "x.yaml: graph_schedule.graphs[1].at: expected times in increasing order (after graphs[0].at = 4 s), got 3",
    ),
    "a time at zero": ([{"at": 0, "followers": MOVED}], {}, "graph_schedule.graphs[0].at: expected a positive number"),
    "a time after the mission": (
        [{"at": 12.0, "followers": MOVED}],
        {},
        "x.yaml: graph_schedule.graphs[0].at: expected a time within the mission (duration 10 s), got 12: the graph "
        "would never be in force",
    ),
    "shorter than a control period": (
        [{"at": 4.0, "followers": MOVED}, {"at": 4.01, "followers": FIG4_CONFIG}],
        {},
        "graph_schedule.graphs[1].at: expected at least one control period (0.02 s) after graph_schedule.graphs[0].at = 4 s",
    ),
    "a follower missing": (
        [{"at": 4.0, "followers": {k: v for k, v in MOVED.items() if k != F4}}],
        {},
        "graph_schedule.graphs[0].followers: missing follower(s) follower_4: every graph lists every follower",
    ),
    "an unknown follower": (
        [{"at": 4.0, "followers": dict(MOVED, follower_9={})}],
        {},
        "graph_schedule.graphs[0].followers.follower_9: unknown follower",
    ),
    "an unknown neighbour": (
        [{"at": 4.0, "followers": dict(MOVED, **{F3: {"neighbours": {"follower_7": 1.0}}})}],
        {},
        "x.yaml: graph_schedule.graphs[0].followers.follower_3.neighbours: unknown agent 'follower_7'",
    ),
    "the leader as a neighbour": (
        [{"at": 4.0, "followers": dict(MOVED, **{F3: {"neighbours": {"leader": 1.0}}})}],
        {},
        "followers.follower_3.neighbours: unknown agent 'leader' (followers: ",
    ),
    "a negative weight": (
        [{"at": 4.0, "followers": dict(MOVED, **{F1: {"leader_weight": -1.0}})}],
        {},
        "graph_schedule.graphs[0].followers.follower_1.leader_weight: expected a number >= 0, got -1",
    ),
    "an unknown key": (
        [{"at": 4.0, "graph": MOVED}],
        {},
        "graph_schedule.graphs[0].graph: unknown key; allowed: at, followers",
    ),
    "no graphs": ([], {}, "graph_schedule.graphs: expected at least one graph"),
    "a negative window": (
        [{"at": 4.0, "followers": MOVED}],
        {"window": -2},
        "graph_schedule.window: expected a positive",
    ),
    "a window that misses a follower": (
        [{"at": 4.0, "followers": B}],
        {"window": 5.0},
        "x.yaml: graph_schedule.window: over [4, 9) s the union of the graphs in force (graph_schedule.graphs[0] "
        "(from 4 s)) leaves follower(s) ['follower_1', 'follower_3', 'follower_4'] without a path from the leader",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_schedule_is_one_error_naming_the_entry(case):
    graphs, extra, words = BAD[case]
    initial = graph(A) if case == "a window that misses a follower" else FIG4
    with pytest.raises(FieldError) as error:
        GraphSchedule.from_fields(section(graphs, **extra), initial, duration=10.0, period=0.02)
    assert words in str(error.value), str(error.value)
    assert "\n" not in str(error.value)


def test_a_valid_section_is_read_with_yaml_aliases_and_empty_followers():
    entries = [{"at": 1.0, "followers": B}, {"at": 2.0, "followers": dict(A, **{F2: None})}]
    schedule = GraphSchedule.from_fields(section(entries, window=2.0), graph(A), duration=3.0, period=0.02)
    assert schedule.starts == (0.0, 1.0, 2.0) and schedule.window == 2.0
    assert schedule.graphs[1].in_neighbours(F4) == {F1: 1.0} and schedule.graphs[2].leader_weight(F2) == 0.0


# -- a follower's view as ROS parameters -----------------------------------------------------------------------
def test_a_followers_schedule_travels_as_flat_parameters_and_back():
    schedule = GraphSchedule(graph(A), alternating(), window=2.0, duration=10.0)
    for f in FIG4.followers:
        view = schedule.follower(f)
        values = view.parameters()
        assert values["times"] == [float(k) for k in range(1, 10)]
        assert len(values["weights"]) == 9 * len(values["sources"]) and values["sources"] == schedule.sources_of(f)
        initial = view.weights(0)
        back = FollowerSchedule.from_parameters(values, initial[0], initial[1], "leader")
        assert back == view, f
    f1 = schedule.follower(F1).parameters()
    assert f1 == {"times": f1["times"], "sources": ["leader"], "weights": [0.0, 1.0] * 4 + [0.0]}
    assert schedule.follower(F1).hears(1) == "nobody (cut off: holds its speed and heading)"


@pytest.mark.parametrize(
    ("values", "words"),
    [
        ({"times": [4.0], "sources": ["follower_1"], "weights": [1.0, 2.0]}, "graph_schedule.weights: expected 1 x 1"),
        ({"times": [4.0, 3.0], "sources": ["a"], "weights": [1.0, 1.0]}, "graph_schedule.times[1]: expected times in"),
        (
            {"times": [4.0], "sources": ["a"], "weights": [math.nan]},
            "graph_schedule.weights[0]: expected a number >= 0",
        ),
        ({"times": [4.0], "sources": []}, "graph_schedule.sources: expected a non-empty list of strings"),
        ({"times": [], "sources": ["a"]}, "graph_schedule.times: expected a non-empty list"),
        ({"times": [4.0], "sources": ["a"], "weights": [1.0], "window": 2.0}, "graph_schedule.window: unknown key"),
    ],
)
def test_bad_schedule_parameters_are_named(values, words):
    with pytest.raises(FieldError, match=words.replace("[", r"\[").replace("]", r"\]")):
        FollowerSchedule.from_parameters(values, {"b": 1.0}, 0.0, "leader")


# -- the speed state carries over a switch ------------------------------------------------------------------
def test_a_weight_change_keeps_the_speed_and_the_next_step_uses_the_new_weights():
    heard = {F1: (0.3, 0.25), F2: (0.1, 0.6)}
    follower = FollowerConsensus({F1: 1.0}, initial_speed=0.0)
    for _ in range(5):
        follower.step(0.2, {F1: heard[F1]}, None, 0.02)
    kept = follower.speed
    follower.reweight({F2: 0.5}, 0.0)
    assert follower.speed == kept and follower.neighbour_weights == {F2: 0.5} and not follower.hears_leader
    fresh = FollowerConsensus({F2: 0.5}, initial_speed=kept)
    assert follower.step(0.2, {F2: heard[F2]}, None, 0.02) == fresh.step(0.2, {F2: heard[F2]}, None, 0.02)
    assert follower.speed == fresh.speed != kept
    # a source the graph in force does not use is not required (it may be silent or stale)
    table = {F2: (1.0, *heard[F2]), "leader": (0.0, 0.0, 0.2)}  # follower_1 never heard; the leader stale
    v, omega, status = follower_decision(follower, table, "leader", 1.02, 0.2, 0.5, 0.02)
    assert status == "ok" and v == fresh.speed
    with pytest.raises(ValueError, match="neighbour_weights.follower_2: expected a positive number"):
        follower.reweight({F2: 0.0})
    assert follower.neighbour_weights == {F2: 0.5}, "a refused change changes nothing"


def test_a_follower_cut_off_holds_its_speed_and_heading():
    follower = FollowerConsensus({F1: 1.0}, initial_speed=0.0)
    follower.step(0.0, {F1: (0.5, 0.3)}, None, 0.02)
    kept = follower.speed
    follower.reweight({}, 0.0)
    for t in (0.02, 0.04, 0.06):
        v, omega, status = follower_decision(follower, {F1: (0.0, 0.5, 0.3)}, "leader", t, 0.7, 0.5, 0.02)
        assert (v, omega, status) == (kept, 0.0, "ok")
    assert follower.speed == kept
    follower.reweight({}, 2.0)  # and it rejoins from the speed it held
    command = follower.step(0.7, {}, (0.9, 0.2), 0.02)
    assert command.v == kept and command.omega == pytest.approx(2.0 * (0.9 - 0.7))
    with pytest.raises(ValueError, match="at least one neighbour"):
        FollowerConsensus({})
    assert FollowerConsensus({}, allow_isolated=True, initial_speed=0.1).step(0.0, {}, None, 0.02).v == 0.1
