"""An agent's wire path (cmas_common.cdr): its odometry read from the bytes, its command and its
healthy state written into templates, field for field the messages rclpy builds and reads (the
slow path, ``CMAS_SLOW_PATHS=agent-wire``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.ros

FRAMES = ["", "w", "world", "a_longer_frame_name"]
AGENTS = ["leader", "f", "follower_1", "follower_1234"]


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("agent", AGENTS)
def test_a_healthy_state_written_into_its_template_is_the_message_s(frame, agent):
    from rclpy.serialization import deserialize_message

    from cmas_common.cdr import StateWire
    from cmas_common.conversions import time_msg
    from cmas_msgs.msg import AgentState

    rng = np.random.default_rng(len(frame) * 31 + len(agent))
    wire = StateWire(frame, agent, len(agent))
    for row in rng.normal(scale=30.0, size=(10, 13)).tolist():
        t, values = abs(row[0]), [*row[1:12], math.nan if row[12] > 0 else row[12]]  # a NaN estimate too
        msg = AgentState()
        msg.header.stamp, msg.header.frame_id = time_msg(t), frame
        msg.agent_id, msg.agent_index = agent, len(agent)
        msg.x, msg.y, msg.heading, msg.speed, msg.turn_rate = values[:5]
        msg.consensus_heading, msg.consensus_speed = values[5:7]
        msg.leader_x, msg.leader_y, msg.leader_heading, msg.leader_speed, msg.leader_turn_rate = values[7:]
        msg.healthy, msg.status = True, "ok"
        got = deserialize_message(wire.encode(t, *values), AgentState)
        assert got.header == msg.header and (got.agent_id, got.agent_index) == (agent, len(agent))
        assert (got.healthy, got.status) == (True, "ok")
        for name in StateWire.FIELDS:  # bit for bit (NaN included)
            assert np.float64(getattr(got, name)).tobytes() == np.float64(getattr(msg, name)).tobytes(), name


def test_a_command_written_into_its_template_is_the_message_s():
    from geometry_msgs.msg import Twist
    from rclpy.serialization import deserialize_message, serialize_message

    from cmas_common.cdr import twist_bytes, twist_command

    for v, omega in np.random.default_rng(3).normal(size=(20, 2)).tolist():
        msg = Twist()
        msg.linear.x, msg.angular.z = v, omega
        data = twist_bytes(v, omega)
        assert deserialize_message(data, Twist) == msg and twist_command(data) == (v, omega)
        assert twist_command(serialize_message(msg)) == (v, omega)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("child", ["", "b", "leader/base_link", "follower_12/base_footprint"])
def test_an_odometry_read_from_its_bytes_is_the_message_s(frame, child):
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    from cmas_common.cdr import OdometryWire, odometry_pose
    from cmas_common.conversions import time_msg
    from cmas_common.wire import planar_quaternion

    rng = np.random.default_rng(len(frame) * 7 + len(child))
    wire = OdometryWire(frame, child)
    for row in rng.normal(scale=10.0, size=(10, 8)).tolist():
        msg = Odometry()
        msg.header.stamp, msg.header.frame_id, msg.child_frame_id = time_msg(abs(row[0])), frame, child
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        p.x, p.y, p.z, q.x, q.y, q.z, q.w = row[1:]
        expected = (msg.header.stamp.sec, msg.header.stamp.nanosec, p.x, p.y, q.x, q.y, q.z, q.w)
        assert odometry_pose(serialize_message(msg)) == expected
        t, x, y, phi = abs(row[0]), row[1], row[2], row[3]  # the simulator's template of the same frames
        stamp = time_msg(t)
        expected = (stamp.sec, stamp.nanosec, x, y, *planar_quaternion(phi))
        assert odometry_pose(wire.encode(t, x, y, phi, 0.1, 0.2)) == expected
