"""The simulator's wire path: odometry written into CDR templates, commands read from their bytes,
field for field what building and converting the messages gives (the slow path,
``CMAS_SLOW_PATHS=sim-wire``). Compared as messages, and as bytes of the same length: rclpy's
serialization leaves the alignment padding as it finds it in memory (seen non-zero), the
template's is zero."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("frame", ["w", "world", "map_frame_12"])
@pytest.mark.parametrize("robot", ["leader", "f", "follower_123"])
def test_the_odometry_template_gives_the_bytes_of_the_message(frame, robot):
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message, serialize_message

    from cmas_common.cdr import OdometryWire
    from cmas_common.conversions import set_quaternion_from_yaw, time_msg

    wire = OdometryWire(frame, f"{robot}/base_link")
    rng = np.random.default_rng(len(frame) * 31 + len(robot))
    for t, x, y, phi, v, omega in rng.normal(scale=50.0, size=(20, 6)).tolist():
        t = abs(t)
        msg = Odometry()
        msg.header.stamp, msg.header.frame_id, msg.child_frame_id = time_msg(t), frame, f"{robot}/base_link"
        msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
        set_quaternion_from_yaw(msg.pose.pose.orientation, phi)
        msg.twist.twist.linear.x, msg.twist.twist.angular.z = v, omega
        data = wire.encode(t, x, y, phi, v, omega)
        assert deserialize_message(data, Odometry) == msg
        assert len(data) == len(serialize_message(msg))


def test_a_command_is_read_from_its_bytes():
    from geometry_msgs.msg import Twist
    from rclpy.serialization import serialize_message

    from cmas_common.cdr import twist_command

    for v, omega in [(0.0, 0.0), (0.2, -1.5), (-3e-9, 7.25), (math.inf, math.nan)]:
        msg = Twist()
        msg.linear.x, msg.angular.z, msg.linear.y, msg.angular.x = v, omega, 5.0, 6.0
        got = twist_command(serialize_message(msg))
        assert got[0] == v and (got[1] == omega or (math.isnan(got[1]) and math.isnan(omega)))


def test_the_wire_path_publishes_what_the_message_path_does(ros_context, monkeypatch):
    """Two simulators, one on each path, fed the same commands: every odometry the same message."""
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message, serialize_message

    from cmas_sim.sim_node import SimulatorNode

    values = {
        "robots": ["r1", "r2"],
        "initial_poses": [0.0, 0.0, 0.3, 1.0, -1.0, -2.0],
        "duration": 0.2,
        "speed": 0.0,
        "command_wait": 60.0,
        "noise_position_std": 0.01,
        "noise_heading_std": 0.01,
        "noise_seed": 4,
    }
    sent: dict[str, list] = {"wire": [], "messages": []}
    sims = {}
    for path in sent:
        if path == "messages":
            monkeypatch.setenv("CMAS_SLOW_PATHS", "sim-wire")
        overrides = [Parameter(name, value=value) for name, value in values.items()]
        sim = SimulatorNode(context=ros_context, parameter_overrides=overrides)
        for pub in sim.odom_pubs:
            pub.publisher.publish = lambda m, out=sent[path]: out.append(
                deserialize_message(m, Odometry) if isinstance(m, bytes) else m
            )
        sims[path] = sim
    assert sims["wire"].raw_wire and not sims["messages"].raw_wire
    command = Twist()
    command.linear.x, command.angular.z = 0.4, 0.7
    for path, sim in sims.items():
        sim.start()
        while not sim.done:
            for robot in range(2):
                if path == "wire":
                    sim._on_cmd_bytes(robot, serialize_message(command))
                else:
                    sim._on_cmd(robot, command)
    assert len(sent["wire"]) == 2 * 11
    assert sent["wire"] == sent["messages"]
    for sim in sims.values():
        sim.destroy_node()


@pytest.mark.parametrize("frame", ["", "w", "world", "a/b_c"])
@pytest.mark.parametrize("robots", [0, 1, 2, 13])
def test_a_surroundings_report_written_and_read_from_bytes_is_the_message_s(frame, robots):
    """The simulator's report of the robots around one robot, written field by field, is the
    message rclpy builds (compared as messages: rclpy's padding and buffer tail are not zero), and
    the agent's raw read gives its numbers from either."""
    from rclpy.serialization import deserialize_message, serialize_message

    from cmas_common.cdr import surroundings_bytes, surroundings_read
    from cmas_common.conversions import time_msg
    from cmas_msgs.msg import Surroundings

    rng = np.random.default_rng(robots * 7 + len(frame))
    for _ in range(5):
        ids = ["".join(rng.choice(list("abcdefg_12"), size=rng.integers(1, 12))) for _ in range(robots)]
        values = [rng.normal(scale=10.0, size=robots) for _ in range(4)]
        t = float(abs(rng.normal()) * 100)
        msg = Surroundings()
        msg.header.stamp, msg.header.frame_id, msg.agent_id = time_msg(t), frame, ids
        msg.x, msg.y, msg.heading, msg.age = (v.tolist() for v in values)
        data = surroundings_bytes(t, frame, ids, *values)
        assert deserialize_message(data, Surroundings) == msg
        for raw in (data, serialize_message(msg)):
            stamp, *read = surroundings_read(raw)
            assert stamp == (msg.header.stamp.sec, msg.header.stamp.nanosec)
            assert all(np.array_equal(a, b) for a, b in zip(read, values))
            *numbers, named = surroundings_read(raw, ids=True)[1:]
            assert named == ids and all(np.array_equal(a, b) for a, b in zip(numbers, values, strict=True))
