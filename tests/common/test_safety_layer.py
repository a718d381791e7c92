"""An agent's safety filter over what it sensed (cmas_common.safety_layer), ROS-free."""

from __future__ import annotations

import math

from cmas_common.actuators import ActuatorLimits
from cmas_common.safety_layer import SafetyLayer, SafetySettings

BURGER = ActuatorLimits(0.22, 2.84)


def layer(**kw) -> SafetyLayer:
    return SafetyLayer(BURGER, 0.02, SafetySettings(min_distance=0.3, body_radius=0.089, **kw))


def test_nothing_near_leaves_the_command_as_it_is_and_counts_no_change():
    safety = layer()
    safety.sense(0.0, [5.0], [5.0], [0.0], [0.0])
    assert safety.apply(0.0, (0.0, 0.0, 0.0), 0.2, 0.1) == (0.2, 0.1)
    assert safety.activity.as_dict() | {"largest_change_at": None} == {
        "steps": 1, "changed": 0, "changed_fraction": 0.0, "infeasible": 0, "largest_change": 0.0,
        "largest_change_at": None, "circulating": 0,
    }  # fmt: skip


def test_a_robot_ahead_makes_it_slow_down_or_turn_and_the_change_is_recorded():
    safety = layer()
    safety.sense(1.0, [0.55], [0.0], [math.pi], [0.0])
    v, omega = safety.apply(1.0, (0.0, 0.0, 0.0), 0.22, 0.0)
    assert (v, omega) != (0.22, 0.0)
    record = safety.activity
    assert record.steps == 1 and record.changed == 1 and record.largest_change > 0 and record.largest_change_at == 1.0


def test_the_age_of_a_reading_grows_with_the_time_since_its_report():
    """The same neighbour 0.65 m ahead: fresh, it leaves the command alone; half a second old (it
    may have come 0.11 m closer since), it makes the robot back off."""
    fresh, old = layer(), layer()
    fresh.sense(0.0, [0.65], [0.0], [math.pi], [0.0])
    old.sense(0.0, [0.65], [0.0], [math.pi], [0.0])
    assert fresh.apply(0.0, (0.0, 0.0, 0.0), 0.22, 0.0) == (0.22, 0.0)
    v_old, _ = old.apply(0.5, (0.0, 0.0, 0.0), 0.22, 0.0)
    assert v_old < 0


def test_an_obstacle_is_kept_clear_without_any_report():
    safety = layer(obstacles=((0.42, 0.0, 0.2),))
    v, omega = safety.apply(0.0, (0.0, 0.0, 0.0), 0.22, 0.0)
    assert v < 0.2 and omega != 0.0


def test_states_heard_from_other_robots_are_avoided_with_their_age():
    """Robots outside cmas: the last state of each other robot, aged from its stamp."""
    fresh, old = layer(), layer()
    fresh.hear("follower_2", 1.0, 0.65, 0.0, math.pi)
    old.hear("follower_2", 0.5, 0.65, 0.0, math.pi)
    assert fresh.apply(1.0, (0.0, 0.0, 0.0), 0.22, 0.0) == (0.22, 0.0)
    v_old, _ = old.apply(1.0, (0.0, 0.0, 0.0), 0.22, 0.0)
    assert v_old < 0
    fresh.hear("follower_2", 1.02, math.nan, 0.0, 0.0)  # a state without a pose is not kept
    assert fresh.apply(1.02, (0.0, 0.0, 0.0), 0.22, 0.0) == (0.22, 0.0)


def test_what_a_scan_shows_is_kept_clear():
    safety = layer()
    assert safety.apply(0.0, (0.0, 0.0, 0.0), 0.22, 0.0) == (0.22, 0.0)
    safety.scan([(0.42, 0.0, 0.2)])
    v, omega = safety.apply(0.0, (0.0, 0.0, 0.0), 0.22, 0.0)
    assert v < 0.2 and omega != 0.0


# -- a team of different robots ------------------------------------------------------------------
WAFFLE = ActuatorLimits(0.26, 1.82)


def head_on_closest(bodies) -> float:
    """Two robots 2 m apart driven at each other at full speed, each through its own layer (a
    Waffle-sized ``big`` and a Burger ``small``), unicycles stepped at 50 Hz: their closest centres."""
    from cmas_common.safety_layer import TeamBodies

    team = None if bodies is None else TeamBodies(("big", "small"), bodies, (0.26, 0.22), (1.82, 2.84), 0.178)
    layers = {
        "big": SafetyLayer(WAFFLE, 0.02, SafetySettings(0.3, 0.153, bodies=team, robot="big")),
        "small": SafetyLayer(BURGER, 0.02, SafetySettings(0.3, 0.089, bodies=team, robot="small")),
    }
    poses = {"big": [0.0, 0.0, 0.0], "small": [2.0, 0.0, math.pi]}
    speed = {"big": 0.26, "small": 0.22}
    closest = math.inf
    for k in range(600):
        t = 0.02 * k
        for me, other in (("big", "small"), ("small", "big")):
            x, y, heading = poses[other]
            layers[me].sense(t, [x], [y], [heading], [0.0], ids=[other])
        commands = {me: layers[me].apply(t, tuple(poses[me]), speed[me], 0.0) for me in poses}
        for me, (v, omega) in commands.items():
            x, y, heading = poses[me]
            poses[me] = [x + 0.02 * v * math.cos(heading), y + 0.02 * v * math.sin(heading), heading + 0.02 * omega]
        closest = min(closest, math.dist(poses["big"][:2], poses["small"][:2]))
    return closest


def test_robots_of_different_sizes_keep_the_clearance_between_their_bodies():
    """min_distance 0.3 m is meant for two Burgers (0.178 m): a Waffle (0.306 m) and a Burger keep
    0.3 + (0.306 + 0.178) / 2 - 0.178 = 0.364 m between centres, the same 0.122 m between bodies;
    a filter that does not know the sizes lets them come to 0.3 m."""
    assert head_on_closest((0.306, 0.178)) >= 0.364  # measured 0.419
    assert 0.3 <= head_on_closest(None) < 0.364  # 0.354: the Waffle's body within 0.122 m of the Burger's
    assert 0.3 <= head_on_closest((0.178, 0.178)) < 0.364  # two of the reference footprint: min_distance


def test_a_robot_sensed_that_is_not_in_the_team_is_taken_as_its_largest_and_fastest():
    from cmas_common.safety_layer import TeamBodies

    team = TeamBodies(("a", "b"), (0.306, 0.178), (0.26, 0.22), (1.82, 2.84), 0.178)
    given = team.neighbours("b", ["a", "intruder", "b"])
    spacings, v_max, omega_max = given["spacings"], given["v_max"], given["omega_max"]
    assert max(abs(spacings - [0.064, 0.064, 0.0])) < 1e-12 and v_max.tolist() == [0.26, 0.26, 0.22]
    assert omega_max.tolist() == [1.82, 2.84, 2.84]
