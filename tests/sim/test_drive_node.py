"""The simulator ramps what each robot does towards its command at the drives' accelerations."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ros


def test_the_robots_speed_up_and_brake_at_the_drives_limits(ros_context):
    from geometry_msgs.msg import Twist
    from rclpy.parameter import Parameter

    from cmas_sim.sim_node import SimulatorNode

    values = {
        "robots": ["r1", "r2"],
        "initial_poses": [0.0] * 6,
        "duration": 0.4,
        "speed": 0.0,
        "command_wait": 60.0,
        "v_accel_max": 2.0,
        "omega_accel_max": 4.0,
    }
    sim = SimulatorNode(context=ros_context, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
    sim.start()
    forward, turn, stop = Twist(), Twist(), Twist()
    forward.linear.x, turn.angular.z = 1.0, 1.0
    while sim.sim_time < 0.3 - 1e-9:
        sim._on_cmd(0, forward)
        sim._on_cmd(1, turn)
    # 200 Hz physics: step k applies min(1, a k dt), so after 60 steps x = 0.01 dt (1 + ... + 60)
    assert sim.applied[0, 0] == pytest.approx(0.6), "2 m/s² for 0.3 s"
    assert sim.poses[0, 0] == pytest.approx(0.005 * 0.01 * 1830)
    assert sim.applied[1, 1] == pytest.approx(1.0), "4 rad/s² reached 1 rad/s at 0.25 s"
    assert sim.poses[1, 2] == pytest.approx(0.005 * (0.02 * 1275 + 10))
    while not sim.done:
        sim._on_cmd(0, stop)
        sim._on_cmd(1, stop)
    assert sim.applied[0, 0] == pytest.approx(0.4), "braking at 2 m/s² too: 0.1 s after the stop"
    assert sim.applied[1, 1] == pytest.approx(0.6)
