"""Every cmas_msgs message goes through ROS intact: in one process and across two."""

from __future__ import annotations

import inspect
import subprocess
import sys
import textwrap

import pytest
from support import spin_until

cmas_msgs = pytest.importorskip("cmas_msgs.msg")
pytestmark = pytest.mark.ros


def all_message_types() -> list[type]:
    """Every message class cmas_msgs defines (a new .msg is covered without editing this test)."""
    return [
        cls for _, cls in inspect.getmembers(cmas_msgs, inspect.isclass) if hasattr(cls, "get_fields_and_field_types")
    ]


def filled(cls, seed: int = 3):
    """An instance of ``cls`` with every field set to a value different from its default."""
    msg = cls()
    for k, (name, type_name) in enumerate(sorted(msg.get_fields_and_field_types().items())):
        value = seed + k
        if type_name in ("double", "float"):
            setattr(msg, name, value + 0.25)
        elif type_name.startswith(("int", "uint", "octet", "byte")):
            setattr(msg, name, value)
        elif type_name == "boolean":
            setattr(msg, name, True)
        elif type_name == "string":
            setattr(msg, name, f"{name}-{value}")
        elif type_name.startswith("sequence<double"):
            setattr(msg, name, [value + 0.5, -value - 0.5, 0.125])
        elif type_name.startswith("sequence<string"):
            setattr(msg, name, [f"{name}-{value}", "robot_2", "r3"])
        elif type_name == "std_msgs/Header":
            msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = value, 1000 * value, "world"
        else:  # pragma: no cover - a new field type must be taught here
            raise AssertionError(f"{cls.__name__}.{name}: no test value for type {type_name}")
    return msg


def test_every_message_has_a_test_value():
    types = all_message_types()
    assert {t.__name__ for t in types} >= {"AgentState", "Surroundings", "TrackingError"}
    for cls in types:
        assert filled(cls) != cls()


@pytest.mark.parametrize("cls", all_message_types(), ids=lambda c: c.__name__)
def test_message_round_trip_in_process(ros_context, executor, cls):
    from rclpy.node import Node

    talker = Node("talker", context=ros_context)
    listener = Node("listener", context=ros_context)
    executor.add_node(talker)
    executor.add_node(listener)
    received = []
    listener.create_subscription(cls, "probe", received.append, 10)
    pub = talker.create_publisher(cls, "probe", 10)
    sent = filled(cls)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0, timeout=10)
    pub.publish(sent)
    assert spin_until(executor, lambda: len(received) > 0, timeout=10)
    assert received[0] == sent


CHILD_PUBLISHER = textwrap.dedent(
    """
    import sys, time, rclpy
    from rclpy.node import Node
    sys.path[:0] = [{tests!r}, {root!r}]  # this folder (test_msgs) and tests/ (conftest)
    import cmas_msgs.msg
    from test_msgs import filled  # its conftest import clears the ROS variables: the domain is passed
    rclpy.init(domain_id={domain})
    node = Node("child_talker")
    pubs = {{name: node.create_publisher(getattr(cmas_msgs.msg, name), "probe_" + name, 10) for name in {names!r}}}
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(p.get_subscription_count() == 0 for p in pubs.values()):
        rclpy.spin_once(node, timeout_sec=0.05)
    for name, pub in pubs.items():
        for _ in range(3):
            pub.publish(filled(getattr(cmas_msgs.msg, name)))
            rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    node.destroy_node()
    rclpy.shutdown()
    """
)


@pytest.mark.processes
def test_messages_cross_process(ros_context, executor, tmp_path):
    """A child process publishes every message type; this process receives each intact."""
    from pathlib import Path

    from rclpy.node import Node

    types = all_message_types()
    listener = Node("listener", context=ros_context)
    executor.add_node(listener)
    received: dict[str, list] = {cls.__name__: [] for cls in types}
    for cls in types:
        listener.create_subscription(cls, "probe_" + cls.__name__, received[cls.__name__].append, 10)
    code = CHILD_PUBLISHER.format(
        tests=str(Path(__file__).parent),
        root=str(Path(__file__).parents[1]),
        names=[c.__name__ for c in types],
        domain=ros_context.get_domain_id(),
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        ok = spin_until(executor, lambda: all(received.values()), timeout=30)
    finally:
        out, _ = child.communicate(timeout=30)
    assert ok, f"not received: {[n for n, v in received.items() if not v]}; child said:\n{out}"
    assert child.returncode == 0, out
    for cls in types:
        assert received[cls.__name__][0] == filled(cls)
