"""The simulator applies each robot's actuator disturbance to the command it integrates."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ros


def test_a_slipping_robot_covers_less_and_a_biased_one_turns(ros_context):
    from geometry_msgs.msg import Twist
    from rclpy.parameter import Parameter

    from cmas_sim.sim_node import SimulatorNode

    values = {
        "robots": ["r1", "r2", "r3"],
        "initial_poses": [0.0] * 9,
        "duration": 0.1,
        "speed": 0.0,
        "command_wait": 60.0,
        "disturbance.slip": [0.0, 0.5, 0.0],
        "disturbance.omega_bias": [0.0, 0.0, 0.2],
    }
    overrides = [Parameter(name, value=value) for name, value in values.items()]
    sim = SimulatorNode(context=ros_context, parameter_overrides=overrides)
    sim.start()
    forward = Twist()
    forward.linear.x = 1.0
    while not sim.done:
        for robot in range(3):
            sim._on_cmd(robot, forward)
    assert sim.poses[0, 0] == pytest.approx(0.1), "undisturbed: 1 m/s for 0.1 s"
    assert sim.poses[1, 0] == pytest.approx(0.05), "half the speed lost to slip"
    assert sim.poses[2, 2] == pytest.approx(0.02), "0.2 rad/s of bias for 0.1 s"
    assert sim.applied[1, 0] == pytest.approx(0.5), "odometry's twist shows what the robot did"
