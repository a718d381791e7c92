"""~/ready: a node's writers and readers matched, on its own side, before a run's clock starts."""

from __future__ import annotations

import pytest
import rclpy
from geometry_msgs.msg import Twist
from std_srvs.srv import Trigger
from support import spin_until

from cmas_common.qos import DATA_QOS, PUBLISHED_QOS
from cmas_common.readiness import MatchGate

pytestmark = pytest.mark.ros


def test_ready_only_once_every_expected_peer_is_matched(ros_context, executor):
    node = rclpy.create_node("gated", context=ros_context)
    peer = rclpy.create_node("peer", context=ros_context)
    for n in (node, peer):
        executor.add_node(n)
    gate = MatchGate()
    gate.expect_readers(node.create_publisher(Twist, "/r/cmd_vel", PUBLISHED_QOS), 2)
    gate.expect_writers(node.create_subscription(Twist, "/r/state_in", lambda m: None, DATA_QOS))
    gate.expect_readers(node.create_publisher(Twist, "/r/unwatched", PUBLISHED_QOS), 0)  # 0: not awaited
    gate.serve(node)
    client = peer.create_client(Trigger, "/gated/ready")
    assert spin_until(executor, client.service_is_ready, 10)

    def ask():
        future = client.call_async(Trigger.Request())
        assert spin_until(executor, future.done, 10)
        return future.result()

    answer = ask()
    assert not answer.success
    assert "/r/cmd_vel (0/2 readers)" in answer.message and "/r/state_in (0/1 writers)" in answer.message
    assert "/r/unwatched" not in answer.message
    peer.create_subscription(Twist, "/r/cmd_vel", lambda m: None, DATA_QOS)
    peer.create_publisher(Twist, "/r/state_in", PUBLISHED_QOS)
    assert spin_until(executor, lambda: gate.unmatched() == ["/r/cmd_vel (1/2 readers)"], 10), gate.unmatched()
    assert not ask().success, "one reader of two is not enough"
    peer.create_subscription(Twist, "/r/cmd_vel", lambda m: None, DATA_QOS)
    assert spin_until(executor, lambda: not gate.unmatched(), 10), gate.unmatched()
    assert ask().success
