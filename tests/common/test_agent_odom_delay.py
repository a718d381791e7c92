"""An agent with ``odom_delay`` decides on the pose it read that long ago (AgentNode, in process)."""

from __future__ import annotations

import math

import pytest
from support import spin_until

pytestmark = pytest.mark.ros


def test_an_agent_with_an_odometry_delay_decides_on_the_late_pose(executor, ros_context):
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from cmas_common.agent_node import AgentNode
    from cmas_common.conversions import set_quaternion_from_yaw, time_msg
    from cmas_common.decisions import AgentDecision
    from cmas_msgs.msg import AgentState

    class Echo(AgentNode):
        """Drives with v = the x it was shown: the command says which pose it decided on."""

        def __init__(self, **kwargs):
            super().__init__("echo", **kwargs)
            self.seen: list[tuple[float, tuple]] = []

        def decide(self, t, pose):
            self.seen.append((t, pose))
            return AgentDecision(pose[0], 0.0, consensus_heading=pose[2], consensus_speed=pose[0])

    agent = Echo(
        context=ros_context,
        namespace="/echo",
        parameter_overrides=[Parameter("odom_delay", value=0.06), Parameter("lockstep_source", value=True)],
    )
    probe = Node("probe", context=ros_context)
    odom = probe.create_publisher(Odometry, "/echo/odom", 10)
    states: list = []
    probe.create_subscription(AgentState, "/echo/state", states.append, 100)
    for node in (agent, probe):
        executor.add_node(node)
    assert spin_until(executor, lambda: odom.get_subscription_count() > 0 and probe.count_publishers("/echo/state"))
    for k in range(8):
        msg = Odometry()
        msg.header.stamp = time_msg(0.02 * k)
        msg.pose.pose.position.x = float(k)
        set_quaternion_from_yaw(msg.pose.pose.orientation, 0.1 * k)
        odom.publish(msg)
        assert spin_until(executor, lambda n=k + 1: len(agent.seen) == n), f"no decision for odometry {k}"
    assert [pose[0] for _, pose in agent.seen] == [0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0], "3 steps late"
    assert [t for t, _ in agent.seen] == pytest.approx([0.02 * k for k in range(8)]), "decided at the present"
    assert spin_until(executor, lambda: len(states) == 8)
    assert [round(s.consensus_heading, 12) for s in states][-1] == round(0.4, 12), "it publishes the late heading"
    assert math.isclose(states[-1].consensus_speed, 4.0)
