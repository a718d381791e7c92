"""A follower reads what it needs of a neighbour's state from its bytes: the same numbers as
from the deserialized message (the slow path, ``CMAS_SLOW_PATHS=follower-wire``)."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("frame", ["", "w", "world", "a_longer_frame_name"])
@pytest.mark.parametrize("agent", ["leader", "f", "follower_1", "follower_1234"])
def test_a_state_read_from_its_bytes_is_the_message_s(frame, agent):
    from rclpy.serialization import serialize_message

    from cmas_common.cdr import state_fields, state_heard
    from cmas_common.conversions import stamp_seconds, time_msg
    from cmas_msgs.msg import AgentState

    rng = np.random.default_rng(len(frame) * 17 + len(agent))
    for values in rng.normal(scale=20.0, size=(10, 13)).tolist():
        msg = AgentState()
        msg.header.stamp, msg.header.frame_id = time_msg(abs(values[0])), frame
        msg.agent_id, msg.agent_index = agent, 3
        msg.x, msg.y, msg.heading, msg.speed, msg.turn_rate = values[1:6]
        msg.consensus_heading, msg.consensus_speed = values[6:8]
        msg.leader_x, msg.leader_y, msg.leader_heading, msg.leader_speed, msg.leader_turn_rate = values[8:13]
        msg.healthy, msg.status = bool(values[0] > 0), "stale neighbour follower_2"
        expected = (stamp_seconds(msg.header.stamp), msg.consensus_heading, msg.consensus_speed, *values[8:13])
        assert state_heard(serialize_message(msg)) == expected == state_fields(msg)
