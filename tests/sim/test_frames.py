"""The team's /tf written as bytes is the TFMessage built field by field (cmas_sim.frames)."""

from __future__ import annotations

import math

import pytest
from rclpy.serialization import deserialize_message

from cmas_sim.frames import TransformsWire, base_frame, odom_frame, transforms_message

tf2_msgs = pytest.importorskip("tf2_msgs.msg")


@pytest.mark.parametrize("robots", [["leader"], ["leader", "follower_1", "f2", "a_much_longer_robot_name_12"]])
def test_the_bytes_hold_the_message_built_field_by_field(robots):
    pairs = [(odom_frame(r), base_frame(r)) for r in robots]
    wire = TransformsWire(pairs)
    for t, k in ((0.0, 0.0), (12.34, 1.0), (1e5 + 0.02, -3.0)):
        poses = [(0.5 * i + k, -1.25 * i, k * math.pi / 3 + i) for i in range(len(robots))]
        built = transforms_message(t, pairs, poses)
        written = deserialize_message(wire.encode(t, poses), tf2_msgs.TFMessage)
        assert written == built
        assert [(x.header.frame_id, x.child_frame_id) for x in written.transforms] == pairs
        yaw = [2 * math.atan2(x.transform.rotation.z, x.transform.rotation.w) for x in written.transforms]
        assert [math.remainder(a - p[2], 2 * math.pi) for a, p in zip(yaw, poses)] == pytest.approx([0.0] * len(robots))
