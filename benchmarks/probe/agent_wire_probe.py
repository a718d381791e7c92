"""Benchmark probe: what the agents' wire path would save, measured before it is written.

``cmas_common.agent_node`` is not this work's file; this probe patches ``AgentNode`` in the node
processes of a benchmark run only (``sitecustomize.py`` beside it, ``CMAS_PROBE=agent-wire``):

- its ``odom`` subscription is raw and the pose is read from the bytes (stamp, position,
  orientation at their CDR offsets), handed to the unchanged ``_on_odom`` as a small stand-in
  object with the fields it reads;
- ``_publish`` of a healthy decision writes ``cmd_vel`` and ``state`` into CDR templates (as the
  simulator's ``OdometryWire`` does) and publishes the bytes; any other status takes the message
  path. The first ``CHECKED`` publications of each agent are compared, deserialized, with the
  messages the unpatched code builds: a mismatch raises (the probe measures the same run).
"""

from __future__ import annotations

import struct
from types import SimpleNamespace

from geometry_msgs.msg import Twist
from rclpy.serialization import deserialize_message, serialize_message

from cmas_common import agent_node
from cmas_common.cdr import CDR_LE
from cmas_common.wire import stamp_from_seconds
from cmas_msgs.msg import AgentState

CHECKED = 50


def _odom(sec, nanosec, x, y, qx, qy, qz, qw) -> SimpleNamespace:
    """The fields of nav_msgs/Odometry that AgentNode._on_odom reads."""
    ns = SimpleNamespace
    orientation = ns(x=qx, y=qy, z=qz, w=qw)
    return ns(
        header=ns(stamp=ns(sec=sec, nanosec=nanosec)), pose=ns(pose=ns(position=ns(x=x, y=y), orientation=orientation))
    )


def odometry_fields(data: bytes):
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    at = 8
    at = (at + 4 + struct.unpack_from("<I", data, 4 + at)[0] + 3) & ~3  # child_frame_id
    at = (at + 4 + struct.unpack_from("<I", data, 4 + at)[0] + 7) & ~7  # pose.position
    x, y, _z, qx, qy, qz, qw = struct.unpack_from("<7d", data, 4 + at)
    return sec, nanosec, x, y, qx, qy, qz, qw


def _marker_offsets(data: bytes, markers: dict) -> dict:
    out = {}
    for name, pattern in markers.items():
        at = data.find(pattern)
        assert at >= 0 and data.find(pattern, at + 1) < 0, name
        out[name] = at
    return out


class StateWire:
    def __init__(self, frame_id: str, agent_id: str, agent_index: int):
        probe = AgentState()
        probe.header.frame_id, probe.agent_id, probe.agent_index = frame_id, agent_id, agent_index
        probe.header.stamp.sec, probe.header.stamp.nanosec = 0x5A3C1E0F, 0x1B2D3F4A
        probe.x = 1.0 + 1 / 3
        probe.consensus_speed = 7.0 + 1 / 23
        probe.healthy, probe.status = True, "ok"
        data = serialize_message(probe)
        at = _marker_offsets(
            data,
            {
                "sec": struct.pack("<i", 0x5A3C1E0F),
                "x": struct.pack("<d", probe.x),
                "cs": struct.pack("<d", probe.consensus_speed),
            },
        )
        assert at["cs"] == at["x"] + 48
        self.stamp_at, self.x_at = at["sec"], at["x"]
        blank = AgentState()
        blank.header.frame_id, blank.agent_id, blank.agent_index = frame_id, agent_id, agent_index
        blank.healthy, blank.status = True, "ok"
        self.template = serialize_message(blank)

    def encode(self, t, x, y, heading, v, omega, ch, cs) -> bytes:
        buf = bytearray(self.template)
        struct.pack_into("<iI", buf, self.stamp_at, *stamp_from_seconds(t))
        struct.pack_into("<7d", buf, self.x_at, x, y, heading, v, omega, ch, cs)
        return bytes(buf)


TWIST = serialize_message(Twist())


def twist_bytes(v: float, omega: float) -> bytes:
    buf = bytearray(TWIST)
    struct.pack_into("<d", buf, 4, v)
    struct.pack_into("<d", buf, 44, omega)
    return bytes(buf)


_init = agent_node.AgentNode.__init__
_publish = agent_node.AgentNode._publish


def __init__(self, node_name, **kwargs):
    def create_subscription(msg_type, topic, callback, qos, **more):
        if topic == "odom":
            return type(self).create_subscription(self, msg_type, topic, self._on_odom_bytes, qos, raw=True)
        return type(self).create_subscription(self, msg_type, topic, callback, qos, **more)

    self.create_subscription = create_subscription
    _init(self, node_name, **kwargs)
    del self.create_subscription
    self._state_wire = StateWire(self.world_frame, self.agent_id, int(self.agent_index))
    self._checked = 0


def _on_odom_bytes(self, data: bytes) -> None:
    if data[:2] != CDR_LE:
        raise ValueError("probe: odometry not in little-endian CDR")
    self._on_odom(_odom(*odometry_fields(data)))


def _publish_wire(self, t, pose, v, omega, consensus_heading, consensus_speed, healthy, status) -> None:
    if not healthy or status != "ok":
        return _publish(self, t, pose, v, omega, consensus_heading, consensus_speed, healthy, status)
    cmd = twist_bytes(v, omega)
    state = self._state_wire.encode(
        t, float(pose[0]), float(pose[1]), float(pose[2]), v, omega, float(consensus_heading), float(consensus_speed)
    )
    if self._checked < CHECKED:  # the same bytes as the messages the unpatched code builds
        self._checked += 1
        sent = []
        self.cmd_pub.publish = self.state_pub.publish = lambda m: sent.append(m)
        self.after_publish = lambda t: None
        try:
            _publish(self, t, pose, v, omega, consensus_heading, consensus_speed, healthy, status)
        finally:
            del self.cmd_pub.publish, self.state_pub.publish, self.after_publish
        if sent != [deserialize_message(cmd, Twist), deserialize_message(state, AgentState)]:
            raise AssertionError("probe: the wire bytes hold other messages than the unpatched code's")
    self.cmd_pub.publish(cmd)
    self.state_pub.publish(state)
    self.after_publish(t)


agent_node.AgentNode.__init__ = __init__
agent_node.AgentNode._on_odom_bytes = _on_odom_bytes
agent_node.AgentNode._publish = _publish_wire
