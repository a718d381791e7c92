"""The follower's inbound layer (issue 12): states delayed in simulated time, applied in release
order (a late old state overwrites a newer one), dropped by the edge's seeded stream; and without
``network.*`` parameters, the states as they arrive.

The node's subscription callback and decision are called directly, in a known order (no DDS, no
spinning): what is tested is what the node does with what it hears.
"""

from __future__ import annotations

import pytest

from cmas_common.fates import draw_stream, fates
from cmas_common.impairments import ChannelSpec, Delay, Loss, NetworkSpec

pytestmark = pytest.mark.ros


def follower(ros_context, network: NetworkSpec | None, **values):
    from rclpy.parameter import Parameter

    from cmas_follower.follower_node import FollowerNode

    params = {
        "agent_index": 3,
        "neighbours": ["follower_1"],
        "neighbour_weights": [1.0],
        "leader_weight": 0.0,
        "neighbour_timeout": 0.5,
        "odom_timeout": 5.0,
        **values,
    }
    if network is not None:
        flat: dict = {}

        def walk(prefix, mapping):
            for k, v in mapping.items():
                walk(f"{prefix}{k}.", v) if isinstance(v, dict) else flat.__setitem__(f"{prefix}{k}", v)

        walk("network.", network.parameters("follower_3", ["follower_1"]))
        params |= flat
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return FollowerNode(context=ros_context, namespace="/follower_3", parameter_overrides=overrides)


def state(t: float, heading: float, speed: float):
    from cmas_common.conversions import time_msg
    from cmas_msgs.msg import AgentState

    msg = AgentState()
    msg.header.stamp = time_msg(t)
    msg.consensus_heading, msg.consensus_speed = heading, speed
    return msg


def test_without_a_network_a_state_is_used_at_once(ros_context):
    node = follower(ros_context, None)
    try:
        assert node.inbox is None and not hasattr(node, "report_pub")
        node._on_state("follower_1", state(0.0, 0.5, 0.2))
        assert node.heard["follower_1"][:3] == (0.0, 0.5, 0.2)  # stamp, heading, speed (then the estimate)
        decision = node.decide(0.0, (0.0, 0.0, 0.0))
        assert decision.status == "ok" and decision.omega == pytest.approx(0.5)
    finally:
        node.destroy_node()


def test_a_delayed_state_is_applied_at_its_release_and_a_late_old_one_overwrites_a_newer(ros_context):
    network = NetworkSpec(seed=0, default=ChannelSpec(Delay("uniform", low=0.0, high=0.3)))
    node = follower(ros_context, network)
    try:
        first, second = (float(d) for d in fates(network.default, draw_stream(0, "follower_1", "follower_3", 2)).delay)
        assert first > 0.02 + second, "seed 0 delays the first state past the second (the case under test)"
        node._on_state("follower_1", state(0.0, 0.1, 0.0))  # released at `first`
        node._on_state("follower_1", state(0.02, 0.7, 0.0))  # released at 0.02 + `second`, earlier
        assert node.decide(0.02 + second - 1e-3, (0.0, 0.0, 0.0)).status == "waiting for follower_1"
        newer = node.decide(0.02 + second + 1e-3, (0.0, 0.0, 0.0))
        assert newer.status == "ok" and newer.omega == pytest.approx(0.7), "the newer state, released first"
        older = node.decide(first + 1e-3, (0.0, 0.0, 0.0))
        assert older.omega == pytest.approx(0.1), "the late old state overwrites it: reordering"
        assert node.heard["follower_1"][0] == 0.0, "its stamp comes with it (its age counts from 0)"
    finally:
        node.destroy_node()


def test_a_fixed_delay_holds_every_state_back_by_exactly_its_value(ros_context):
    network = NetworkSpec(seed=0, default=ChannelSpec(Delay("fixed", value=0.1)))
    node = follower(ros_context, network)
    try:
        headings = []
        for k in range(20):
            t = 0.02 * k
            node._on_state("follower_1", state(t, float(k), 0.0))
            decision = node.decide(t, (0.0, 0.0, 0.0))
            headings.append(decision.omega if decision.status == "ok" else None)
        # at t = 0.02 k the follower holds the state stamped 0.02 (k - 5): omega = heading_j - 0
        assert headings[:5] == [None] * 5
        assert headings[5:] == pytest.approx([float(k - 5) for k in range(5, 20)])
    finally:
        node.destroy_node()


def test_lost_states_are_the_streams_and_are_counted(ros_context):
    network = NetworkSpec(seed=4, default=ChannelSpec(loss=Loss("bernoulli", p=0.5)))
    node = follower(ros_context, network)
    try:
        kept = fates(network.default, draw_stream(4, "follower_1", "follower_3", 40)).delivered
        applied = []
        for k in range(40):
            t = 0.02 * k
            node._on_state("follower_1", state(t, float(k), 0.0))
            node.decide(t, (0.0, 0.0, 0.0))
            applied.append(node.heard.get("follower_1", (None,))[0] == pytest.approx(t))
        assert applied == list(kept), "a state is used exactly when the stream keeps it"
        (edge,) = node.inbox.stats()
        assert (edge["offered"], edge["delivered"], edge["applied"]) == (40, int(kept.sum()), int(kept.sum()))
    finally:
        node.destroy_node()


def test_a_delay_the_timeout_cannot_hold_is_refused_naming_both(ros_context):
    network = NetworkSpec(seed=0, default=ChannelSpec(Delay("fixed", value=0.5)))
    with pytest.raises(ValueError, match=r"neighbour_timeout: expected more than 0.52 s .*follower_1, 0.5 s.*got 0.5"):
        follower(ros_context, network)
