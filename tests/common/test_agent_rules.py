"""The agents' decision rules as pure functions (the nodes and the replay check share them)."""

from __future__ import annotations

import math

import pytest

from cmas_common.actuators import ActuatorLimits
from cmas_common.decisions import decision_due
from cmas_follower.consensus import FollowerConsensus, follower_decision
from cmas_leader.trajectories import reference_from_parameters


def test_decision_due_once_per_control_period():
    stamps = [0.0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.04]  # odometry at 200 Hz, control at 50 Hz
    last, decided = None, []
    for t in stamps:
        if decision_due(t, last, 50.0):
            decided.append(t)
            last = t
    assert decided == [0.0, 0.02, 0.04]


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


def test_limits_from_ros_parameters():
    assert ActuatorLimits.from_parameters(0.0, -1.0) == ActuatorLimits()
    assert ActuatorLimits.from_parameters(0.22, 2.84) == ActuatorLimits(0.22, 2.84)


def test_reference_from_flat_ros_parameters():
    path = reference_from_parameters(
        {"type": "waypoints", "waypoints": [0.0, 0.0, 2.0, 0.0, 2.0, 2.0, 0.0, 2.0], "speed": 0.2}
    )
    assert path.sample(0.0).v == pytest.approx(0.2, rel=0.2)
    with pytest.raises(ValueError, match="reference.radius"):
        reference_from_parameters({"type": "circle", "radius": -1.0})
