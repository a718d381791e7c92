"""A follower's use of the leader observer (cmas_follower.leader_tracking), ROS-free: the
estimate through two hops, the formation step, and the turn rate fed forward into Section 5."""

from __future__ import annotations

import math

import pytest

from cmas_common.actuators import ActuatorLimits
from cmas_follower.consensus import FollowerConsensus, follower_decision
from cmas_follower.formation import FormationTracker, place_reference
from cmas_follower.graph import CommunicationGraph
from cmas_follower.leader_observer import LeaderObserver, propagate
from cmas_follower.leader_tracking import WAITING_FOR_ESTIMATE, LeaderTracking

BURGER = ActuatorLimits(0.22, 2.84)
T = 0.02
V, OMEGA = 0.15, 0.075  # the leader on the 2 m circle


def leader_at(t: float) -> tuple[float, float, float]:
    return propagate(0.0, -2.0, 0.0, V, OMEGA, t)


def state(t: float, pose, estimate) -> tuple:
    """What a follower hears (cmas_common.cdr.StateHeard): stamp, consensus heading and speed, estimate."""
    return (t, pose[2], V, *estimate)


def unicycle(pose, v, omega):
    return propagate(*pose, v, omega, T)


def test_a_follower_two_hops_from_the_leader_reaches_its_place():
    """follower_2 hears only follower_1, which hears the leader: from follower_1's shared estimate
    it drives to its place within 5 cm and its estimate matches the leader."""
    graph = CommunicationGraph.from_edges(["f1", "f2"], [("f2", "f1", 1.0)], {"f1": 1.0})
    places = {"f1": (-0.6, 0.0), "f2": (0.0, -0.6)}
    trackers = {
        f: LeaderTracking(LeaderObserver.from_graph(graph, f), "leader", FormationTracker(places[f], BURGER))
        for f in places
    }
    poses = {"f1": (-0.9, -2.3, 0.0), "f2": (0.4, -2.9, 0.5)}
    heard: dict[str, dict] = {"f1": {}, "f2": {}}
    shared = {}
    for k in range(1500):  # 30 s
        t = k * T
        leader = leader_at(t)
        heard["f1"]["leader"] = state(t, leader, (*leader, V, OMEGA))
        if "f1" in shared:
            heard["f2"]["f1"] = shared["f1"]  # one step late
        steps = {f: trackers[f].formation_step(t, poses[f], heard[f]) for f in places}
        for f, step in steps.items():
            if step.estimate is not None:
                shared[f] = state(t, poses[f], step.estimate.as_array().tolist())
            poses[f] = unicycle(poses[f], step.v, step.omega)
    assert steps["f2"].status == "ok" and steps["f2"].distance < 0.05
    x, y, *_ = place_reference((*leader_at(t + T), V, OMEGA), places["f2"])
    assert math.hypot(x - poses["f2"][0], y - poses["f2"][1]) < 0.05
    estimate = steps["f2"].estimate
    assert estimate is not None and math.hypot(estimate.x - leader[0], estimate.y - leader[1]) < 1e-6


def test_without_any_source_the_formation_step_waits_and_a_stale_one_stops_it():
    tracking = LeaderTracking(LeaderObserver({}, 1.0, timeout=0.5), "leader", FormationTracker((0.0, 0.6), BURGER))
    assert tracking.formation_step(0.0, (0.0, 0.0, 0.0), {}).status == WAITING_FOR_ESTIMATE
    heard = {"leader": state(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, V, 0.0))}
    assert tracking.formation_step(0.0, (0.0, 0.5, 0.0), heard).status == "ok"
    late = tracking.formation_step(0.7, (0.0, 0.5, 0.0), heard)
    assert late.status.startswith("stale neighbour leader") and (late.v, late.omega) == (0.0, 0.0)


@pytest.mark.parametrize("observer", [False, True])
def test_the_observer_removes_the_steady_heading_lag_of_the_paper_protocol(observer):
    """Fig. 4's graph on the leader's turn: eq. (30) alone lags by omega_r (L + M)^-1 1 (0.075 and
    0.15 rad for the one- and two-hop followers); with the observer's turn rate fed forward the
    lag goes to zero, but for the step a neighbour's heading is late here: omega_r T = 0.0015 rad
    for the followers two hops away."""
    graph = CommunicationGraph.paper_fig4()
    consensus = {f: FollowerConsensus.from_graph(graph, f, initial_speed=V) for f in graph.followers}
    tracking = {f: LeaderTracking(LeaderObserver.from_graph(graph, f), "leader") for f in graph.followers}
    headings = {f: 0.0 for f in graph.followers}
    shared: dict[str, tuple] = {}
    for k in range(3000):  # 60 s
        t = k * T
        leader = leader_at(t)
        sent = dict(shared)
        for f in graph.followers:
            heard = {j: sent[j] for j in graph.in_neighbours(f) if j in sent}
            if graph.leader_weight(f) > 0:
                heard["leader"] = state(t, leader, (*leader, V, OMEGA))
            estimate = tracking[f].estimate(t, heard) if observer else None
            feedforward = None if estimate is None else estimate.omega
            v, omega, status = follower_decision(consensus[f], heard, "leader", t, headings[f], 0.5, T, feedforward)
            if estimate is not None:
                shared[f] = (t, headings[f], v, *estimate.as_array().tolist())
            elif observer is False:
                shared[f] = (t, headings[f], v, *(math.nan,) * 5)
            headings[f] += omega * T
    lags = {f: leader_at(t + T)[2] - headings[f] for f in graph.followers}
    if observer:
        assert max(abs(lag) for lag in lags.values()) <= OMEGA * T + 1e-9, lags
    else:
        assert lags["follower_1"] == pytest.approx(OMEGA, abs=0.01)
        assert lags["follower_3"] == pytest.approx(2 * OMEGA, abs=0.01)
