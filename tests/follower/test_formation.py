"""The formation protocol (cmas_follower.formation): shapes, the place's path, the feasibility
check, and the tracking law with the observer."""

import math

import numpy as np
import pytest

from cmas_common.actuators import ActuatorLimits
from cmas_follower.formation import (
    FormationError,
    FormationTracker,
    assign_places,
    check_formation,
    circle,
    line,
    min_cost_assignment,
    place_reference,
    place_speed,
    shape,
    wedge,
)
from cmas_follower.graph import CommunicationGraph
from cmas_follower.leader_observer import LeaderEstimate, LeaderObserver, propagate

BURGER = ActuatorLimits(0.22, 2.84)
T = 0.02


def pairwise(points):
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    return d[np.triu_indices(len(points), 1)]


@pytest.mark.parametrize("make", [line, wedge, circle, lambda n, s: line(n, s, abreast=False)])
def test_shapes_keep_their_spacing_and_leave_the_leader_alone(make):
    places = make(5, 0.6)
    assert places.shape == (5, 2)
    with_leader = np.vstack([[0.0, 0.0], places])
    assert pairwise(with_leader).min() >= 0.6 - 1e-12


def test_shapes_by_name_and_bad_arguments():
    np.testing.assert_array_equal(shape("wedge", 3, 0.5), wedge(3, 0.5))
    with pytest.raises(FormationError, match="shape: expected one of line, wedge, circle"):
        shape("star", 3, 0.5)
    with pytest.raises(FormationError, match="spacing: expected a positive number"):
        line(3, 0.0)
    with pytest.raises(FormationError, match="n: expected a whole number >= 1"):
        circle(0, 0.5)


def test_a_place_on_a_circle_moves_at_omega_times_its_distance_from_the_centre():
    v, omega = 0.2, 0.1  # the 2 m circle; the centre is 2 m to the leader's left
    for offset in [(0.0, 0.5), (0.0, -0.5), (-0.6, 0.3), (0.4, -1.0)]:
        r = math.hypot(offset[0], 2.0 - offset[1])
        assert place_speed(offset, v, omega) == pytest.approx(omega * r)
    x, y, heading, speed, turn = place_reference((2.0, 0.0, math.pi / 2, v, omega), (0.0, -0.5))
    assert (x, y, heading, speed, turn) == pytest.approx((2.5, 0.0, math.pi / 2, 0.25, 0.1))


def test_a_formation_within_the_limits_is_accepted():
    places = dict(zip("abcde", circle(5, 0.6), strict=True))
    check_formation(places, 0.15, 0.075, BURGER)
    check_formation(places, (0.1, 0.15), (0.0, 0.075), BURGER)


def test_a_formation_the_limits_cannot_hold_is_refused_naming_the_follower():
    places = {"follower_1": (0.0, 0.5), "follower_2": (0.0, -0.5)}
    with pytest.raises(FormationError) as refused:
        check_formation(places, 0.2, 0.1, BURGER)  # the paper's circle: the outer place needs 0.25 m/s
    message = str(refused.value)
    assert message.startswith("follower_2: its place (0, -0.5) m in the leader's frame moves at 0.25 m/s")
    assert "v_r = 0.2 m/s, omega_r = 0.1 rad/s (2.5 m from the circle's centre)" in message
    assert "more than 0.9 v_max = 0.198 m/s" in message
    with pytest.raises(FormationError, match="follower_2: .* at v_r = 0.15 m/s, omega_r = 0.1 rad/s"):
        check_formation(places, (0.1, 0.15), (0.0, 0.1), ActuatorLimits(0.22, 2.84), fraction=0.8)
    with pytest.raises(FormationError, match=r"omega_r: the reference turns at up to 3 rad/s"):
        check_formation(places, 0.0, (-3.0, 0.0), BURGER)


def test_on_a_circle_the_follower_settles_on_its_place_with_no_heading_error():
    """Exact leader knowledge, the 50 Hz hold, Burger limits: the follower starts 0.4 m off and
    ends on its place, its heading on the place's own path to far better than 0.01 rad."""
    tracker = FormationTracker((-0.6, 0.3), BURGER)
    leader = LeaderEstimate(2.0, 0.0, math.pi / 2, 0.15, 0.075, 0.0)
    start = place_reference(leader, (-0.6, 0.3))
    pose = (start[0] - 0.4, start[1], start[2] + 0.5)
    for k in range(int(60 / T)):
        cmd = tracker.command(pose, leader.at(k * T))
        assert abs(cmd.v) <= 0.22 and abs(cmd.omega) <= 2.84
        pose = propagate(*pose, cmd.v, cmd.omega, T)
    final = tracker.command(pose, leader.at(int(60 / T) * T))
    assert final.distance < 1e-6 and abs(final.e_heading) < 1e-6


def test_a_follower_two_hops_from_the_leader_reaches_its_place():
    """Follower 2 hears only follower 1's estimate, follower 1 only the leader: follower 2 gets
    to its place from its observer alone."""
    chain = CommunicationGraph.from_edges([1, 2], [(2, 1, 1.0)], {1: 1.0})
    observers = {f: LeaderObserver.from_graph(chain, f) for f in chain.followers}
    offsets = {1: (-0.6, 0.0), 2: (-1.2, 0.0)}
    trackers = {f: FormationTracker(offsets[f], BURGER) for f in offsets}
    truth = LeaderEstimate(2.0, 0.0, math.pi / 2, 0.15, 0.075, 0.0)
    poses = {1: (1.5, -1.0, math.pi / 2), 2: (2.5, -1.5, math.pi / 2)}
    shared: dict = {}
    for k in range(int(60 / T)):
        t = k * T
        estimates = {1: observers[1].update(t, {}, truth.at(t)), 2: observers[2].update(t, shared)}
        for f, est in estimates.items():
            cmd = trackers[f].command(poses[f], est) if est is not None else None
            if cmd is not None:
                poses[f] = propagate(*poses[f], cmd.v, cmd.omega, T)
        shared = {1: estimates[1]}
    place = place_reference(truth.at(60.0), offsets[2])
    assert math.hypot(place[0] - poses[2][0], place[1] - poses[2][1]) < 1e-3
    assert abs(math.remainder(place[2] - poses[2][2], 2 * math.pi)) < 0.01


def test_bad_tracker_arguments_are_refused_by_name():
    with pytest.raises(FormationError, match=r"offset: expected \(a_x, a_y\)"):
        FormationTracker((1.0,), BURGER)
    with pytest.raises(FormationError, match="ky: expected a positive number"):
        FormationTracker((0.0, 1.0), BURGER, ky=-1.0)


def test_the_assignment_is_the_cheapest_permutation():
    import itertools

    rng = np.random.default_rng(5)
    for n in (1, 2, 4, 6):
        for _ in range(20):
            cost = rng.integers(0, 4, (n, n)).astype(float)  # many ties
            ours = min_cost_assignment(cost)
            best = min(sum(cost[i, p[i]] for i in range(n)) for p in itertools.permutations(range(n)))
            assert sorted(ours) == list(range(n)) and cost[np.arange(n), ours].sum() == best


def test_places_go_to_the_nearest_followers():
    places = circle(5, 0.6)
    leader = (1.0, 2.0, 0.7)
    c, s = math.cos(0.7), math.sin(0.7)
    world = np.array([1.0, 2.0]) + places @ np.array([[c, s], [-s, c]])
    order = [3, 0, 4, 1, 2]
    assert list(assign_places(world[order] + 0.05, leader, places)) == order
    with pytest.raises(FormationError, match="4 followers for 5 places"):
        assign_places(world[:4], leader, places)
