"""The agents' shared decision rules as pure functions (the nodes and the replay check share them).

The follower's decision is tested in tests/follower/test_consensus.py, the leader's reference from
ROS parameters in tests/leader/test_trajectories.py."""

from __future__ import annotations

from cmas_common.actuators import ActuatorLimits
from cmas_common.decisions import decision_due


def test_decision_due_once_per_control_period():
    stamps = [0.0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.04]  # odometry at 200 Hz, control at 50 Hz
    last, decided = None, []
    for t in stamps:
        if decision_due(t, last, 50.0):
            decided.append(t)
            last = t
    assert decided == [0.0, 0.02, 0.04]


def test_limits_from_ros_parameters():
    assert ActuatorLimits.from_parameters(0.0, -1.0) == ActuatorLimits()
    assert ActuatorLimits.from_parameters(0.22, 2.84) == ActuatorLimits(0.22, 2.84)
