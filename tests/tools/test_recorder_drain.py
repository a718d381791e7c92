"""The recorder's drain after the stop waits for the run's own topics, not for ``drain_ignores``
(robots outside cmas that never stop publishing odometry), which it still records."""

from __future__ import annotations

import pytest
from support import spin_until

pytestmark = pytest.mark.ros


def test_drain_ignores_are_recorded_but_not_counted_as_activity(ros_context, executor, tmp_path):
    import rclpy
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from cmas_tools.bag.recorder_node import RecorderNode

    talker = rclpy.create_node("talker", context=ros_context)
    endless = talker.create_publisher(String, "/robot/odom", 10)
    own = talker.create_publisher(String, "/leader/state", 10)
    executor.add_node(talker)
    recorder = RecorderNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("output", value=str(tmp_path / "bag")),
            Parameter("topics", value=["/robot/odom", "/leader/state"]),
            Parameter("drain_ignores", value=["/robot/odom"]),
        ],
    )
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: endless.get_subscription_count() >= 1 and own.get_subscription_count() >= 1)
        own.publish(String(data="the run's"))
        assert spin_until(executor, lambda: recorder.counts.get("/leader/state") == 1)
        still = recorder.activity()
        for k in range(5):
            endless.publish(String(data=f"odometry {k}"))
        assert spin_until(executor, lambda: recorder.counts.get("/robot/odom") == 5), recorder.counts
        assert recorder.activity() == still == 1, "the endless topic is recorded, not watched by the drain"
        own.publish(String(data="the run's again"))
        assert spin_until(executor, lambda: recorder.activity() == 2)
    finally:
        recorder.close()
