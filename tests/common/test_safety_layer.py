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
