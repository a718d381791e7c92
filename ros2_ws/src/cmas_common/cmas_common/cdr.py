"""The bytes of the messages on cmas's hot paths, in one place: CDR templates and raw readers.

On big teams the simulator writes every odometry into a CDR template (:class:`OdometryWire`) and
reads every command from its bytes (:func:`twist_command`), a follower reads its neighbours'
states from theirs (:func:`state_heard`), and every agent reads its odometry from its bytes
(:func:`odometry_pose`) and writes its command and healthy state into templates
(:func:`twist_bytes`, :class:`StateWire`): the same messages as rclpy's, without building Python
message objects (tested field for field: tests/sim/test_sim_wire.py,
tests/follower/test_follower_wire.py). Every one speaks little-endian plain CDR (XCDR1,
:data:`CDR_LE`) and deserializes any other encoding. What a stamp and a quaternion do to a time and
a heading is :mod:`cmas_common.wire` (ROS-free, shared with the offline simulators).

For benchmarks only, ``CMAS_SLOW_PATHS`` (comma-separated names) takes back the path a speed-up
replaced (:mod:`cmas_common.slow_paths`).
"""

from __future__ import annotations

import struct

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message

from cmas_common.wire import planar_quaternion, seconds_from_stamp, stamp_from_seconds
from cmas_msgs.msg import AgentState, Surroundings

__all__ = [
    "CDR_LE",
    "OdometryWire",
    "StateHeard",
    "StateWire",
    "marker_offsets",
    "odometry_pose",
    "state_fields",
    "state_heard",
    "surroundings_bytes",
    "surroundings_read",
    "twist_bytes",
    "twist_command",
]

#: The CDR encapsulation of the little-endian plain CDR (XCDR1) cmas's messages are sent in.
CDR_LE = b"\x00\x01"


def marker_offsets(data: bytes, markers: dict[str, bytes]) -> dict[str, int]:
    """Where each marker's bytes occur, once, in ``data`` (a message serialized with them)."""
    offsets = {}
    for name, pattern in markers.items():
        at = data.find(pattern)
        if at < 0 or data.find(pattern, at + 1) >= 0:
            raise ValueError(f"{name}: its marker occurs {'never' if at < 0 else 'twice'} in the serialized message")
        offsets[name] = at
    return offsets


class OdometryWire:
    """One robot's Odometry as CDR bytes, written into a template instead of built as a message.

        rclpy's ``publish(Odometry)`` builds about fifteen Python objects and converts them to C; this
        writes the stamp, pose and twist into the bytes ``serialize_message`` gives for the same
        frames (located once, by serializing marker values), and the publisher sends them as they are
        (``publish_raw``). They hold the same message, field for field (``tests/sim/test_sim_wire.py``);
    the alignment padding is zero, where rclpy's serialization leaves whatever its buffer held.
    """

    def __init__(self, frame_id: str, child_frame_id: str):
        probe = Odometry()
        probe.header.frame_id, probe.child_frame_id = frame_id, child_frame_id
        probe.header.stamp.sec, probe.header.stamp.nanosec = 0x5A3C1E0F, 0x1B2D3F4A
        pose, twist = probe.pose.pose, probe.twist.twist
        values = dict(x=1.0 + 1 / 3, y=2.0 + 1 / 7, z=3.0 + 1 / 11, qx=4.0 + 1 / 13, qy=5.0 + 1 / 17)
        values |= dict(qz=6.0 + 1 / 19, qw=7.0 + 1 / 23, v=8.0 + 1 / 29, omega=9.0 + 1 / 31)
        pose.position.x, pose.position.y, pose.position.z = values["x"], values["y"], values["z"]
        o = pose.orientation
        o.x, o.y, o.z, o.w = values["qx"], values["qy"], values["qz"], values["qw"]
        twist.linear.x, twist.angular.z = values["v"], values["omega"]
        markers = {k: struct.pack("<d", v) for k, v in values.items()}
        markers |= {"sec": struct.pack("<i", 0x5A3C1E0F), "nanosec": struct.pack("<I", 0x1B2D3F4A)}
        data = serialize_message(probe)
        at = marker_offsets(data, markers)
        if data[:2] != CDR_LE or at["nanosec"] != at["sec"] + 4:
            raise ValueError(f"Odometry: unexpected serialized layout {data[:2]!r}, {at}")
        for prev, name in zip(("x", "y", "z", "qx", "qy", "qz"), ("y", "z", "qx", "qy", "qz", "qw")):
            if at[name] != at[prev] + 8:
                raise ValueError(f"Odometry: pose fields not contiguous: {at}")
        self.stamp_at, self.pose_at, self.v_at, self.omega_at = at["sec"], at["x"], at["v"], at["omega"]
        blank = Odometry()
        blank.header.frame_id, blank.child_frame_id = frame_id, child_frame_id
        self.template = serialize_message(blank)

    def encode(self, t: float, x: float, y: float, phi: float, v: float, omega: float) -> bytes:
        """The serialized Odometry stamped ``t``, at (x, y, heading phi), moving at (v, omega)."""
        buf = bytearray(self.template)
        struct.pack_into("<iI", buf, self.stamp_at, *stamp_from_seconds(t))
        struct.pack_into("<7d", buf, self.pose_at, x, y, 0.0, *planar_quaternion(phi))
        struct.pack_into("<d", buf, self.v_at, v)
        struct.pack_into("<d", buf, self.omega_at, omega)
        return bytes(buf)


def _twist_offsets() -> tuple[int, int]:
    probe = Twist()
    probe.linear.x, probe.angular.z = 1.0 + 1 / 3, 2.0 + 1 / 7
    at = marker_offsets(
        serialize_message(probe), {"v": struct.pack("<d", 1.0 + 1 / 3), "w": struct.pack("<d", 2.0 + 1 / 7)}
    )
    return at["v"], at["w"]


def twist_command(data: bytes) -> tuple[float, float]:
    """(linear.x, angular.z) of a serialized geometry_msgs/Twist, read at their offsets (plain
    little-endian CDR; any other encoding is deserialized)."""
    if data[:2] == CDR_LE:
        return struct.unpack_from("<d", data, TWIST_V_AT)[0], struct.unpack_from("<d", data, TWIST_OMEGA_AT)[0]
    msg = deserialize_message(data, Twist)
    return msg.linear.x, msg.angular.z


TWIST_V_AT, TWIST_OMEGA_AT = _twist_offsets()


def odometry_pose(data: bytes) -> tuple[int, int, float, float, float, float, float, float]:
    """(stamp sec, nanosec, x, y, qx, qy, qz, qw) of a serialized nav_msgs/Odometry, read from its
    bytes without building the message (about fifteen Python objects; docs/benchmarks.md): after
    the stamp come the strings frame_id and child_frame_id (a length, the characters), then the
    pose's position and orientation, seven float64 aligned on 8 bytes from the body's start. Any
    other encoding than plain little-endian CDR is deserialized."""
    if data[:2] != CDR_LE:
        msg = deserialize_message(data, Odometry)
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        return msg.header.stamp.sec, msg.header.stamp.nanosec, p.x, p.y, q.x, q.y, q.z, q.w
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    at = 8  # body offsets: the frame_id's length
    at = (at + 4 + struct.unpack_from("<I", data, 4 + at)[0] + 3) & ~3  # the child_frame_id's length
    at = (at + 4 + struct.unpack_from("<I", data, 4 + at)[0] + 7) & ~7  # pose.pose.position.x
    x, y, _z, qx, qy, qz, qw = struct.unpack_from("<7d", data, 4 + at)
    return sec, nanosec, x, y, qx, qy, qz, qw


#: geometry_msgs/Twist of (0, 0) as CDR: the template :func:`twist_bytes` writes into.
_TWIST_TEMPLATE = serialize_message(Twist())


def twist_bytes(v: float, omega: float) -> bytes:
    """The serialized geometry_msgs/Twist with linear.x ``v`` and angular.z ``omega`` (the rest 0)."""
    buf = bytearray(_TWIST_TEMPLATE)
    struct.pack_into("<d", buf, TWIST_V_AT, v)
    struct.pack_into("<d", buf, TWIST_OMEGA_AT, omega)
    return bytes(buf)


class StateWire:
    """One agent's healthy cmas_msgs/AgentState (``healthy`` true, ``status`` "ok") as CDR bytes,
    written into a template as :class:`OdometryWire` writes odometry: the stamp and the twelve
    float64 from ``x`` to ``leader_turn_rate``, contiguous after ``agent_index``. Any other
    status goes the message's way (its string changes the layout)."""

    #: the float64 fields written, in the message's order
    FIELDS = (
        "x", "y", "heading", "speed", "turn_rate", "consensus_heading", "consensus_speed",
        "leader_x", "leader_y", "leader_heading", "leader_speed", "leader_turn_rate",
    )  # fmt: skip

    def __init__(self, frame_id: str, agent_id: str, agent_index: int):
        probe = _state(frame_id, agent_id, agent_index)
        probe.header.stamp.sec, probe.header.stamp.nanosec = 0x5A3C1E0F, 0x1B2D3F4A
        values = {name: k + 1.0 + 1.0 / (3 + 2 * k) for k, name in enumerate(self.FIELDS)}
        for name, value in values.items():
            setattr(probe, name, value)
        markers = {name: struct.pack("<d", value) for name, value in values.items()}
        markers["sec"] = struct.pack("<i", 0x5A3C1E0F)
        data = serialize_message(probe)
        at = marker_offsets(data, markers)
        if data[:2] != CDR_LE or any(at[n] != at["x"] + 8 * k for k, n in enumerate(self.FIELDS)):
            raise ValueError(f"AgentState: unexpected serialized layout {data[:2]!r}, {at}")
        self.stamp_at, self.values_at = at["sec"], at["x"]
        self.template = serialize_message(_state(frame_id, agent_id, agent_index))

    def encode(self, t: float, *values: float) -> bytes:
        """The serialized healthy state stamped ``t`` with the twelve :data:`FIELDS` ``values``."""
        buf = bytearray(self.template)
        struct.pack_into("<iI", buf, self.stamp_at, *stamp_from_seconds(t))
        struct.pack_into("<12d", buf, self.values_at, *values)
        return bytes(buf)


def _state(frame_id: str, agent_id: str, agent_index: int) -> AgentState:
    msg = AgentState()
    msg.header.frame_id, msg.agent_id, msg.agent_index = frame_id, agent_id, agent_index
    msg.healthy, msg.status = True, "ok"
    return msg


#: What a follower takes of a state it hears: (stamp in s, consensus_heading, consensus_speed,
#: leader_x, leader_y, leader_heading, leader_speed, leader_turn_rate).
StateHeard = tuple[float, float, float, float, float, float, float, float]


def state_heard(data: bytes) -> StateHeard:
    """What :meth:`FollowerNode._on_state` takes of a serialized cmas_msgs/AgentState
    (:data:`StateHeard`), read from its bytes without building a message (about 13 us of Python
    objects per state heard; docs/benchmarks.md). Plain little-endian CDR: after the stamp come the
    strings frame_id and agent_id (a length, the characters), agent_index (uint32), then twelve
    float64 from x to leader_turn_rate, aligned on 8 bytes from the body's start (after the 4-byte
    encapsulation). Any other encoding is deserialized."""
    if data[:2] != CDR_LE:
        return state_fields(deserialize_message(data, AgentState))
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    at = 8  # body offsets: the frame_id's length
    at = (at + 4 + struct.unpack_from("<I", data, 4 + at)[0] + 3) & ~3  # the agent_id's length
    at = (at + 4 + struct.unpack_from("<I", data, 4 + at)[0] + 3) & ~3  # agent_index
    at = (at + 4 + 7) & ~7  # x
    return (seconds_from_stamp(sec, nanosec), *struct.unpack_from("<7d", data, 4 + at + 5 * 8))


def state_fields(msg: AgentState) -> StateHeard:
    """:data:`StateHeard` of a message (the slow path, and the reference of the fast one)."""
    return (
        seconds_from_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec),
        msg.consensus_heading,
        msg.consensus_speed,
        msg.leader_x,
        msg.leader_y,
        msg.leader_heading,
        msg.leader_speed,
        msg.leader_turn_rate,
    )


def _align(buffer: bytearray, boundary: int) -> None:
    """Pad ``buffer`` (encapsulation included) so that the body's next field is aligned."""
    buffer.extend(b"\0" * (-(len(buffer) - 4) % boundary))


def _put_string(buffer: bytearray, text: str) -> None:
    _align(buffer, 4)
    data = text.encode()
    buffer.extend(struct.pack("<I", len(data) + 1))
    buffer.extend(data + b"\0")


def _put_doubles(buffer: bytearray, values) -> None:
    values = np.ascontiguousarray(values, dtype="<f8")
    _align(buffer, 4)
    buffer.extend(struct.pack("<I", len(values)))
    if len(values):
        _align(buffer, 8)
        buffer.extend(values.tobytes())


def surroundings_bytes(t: float, frame_id: str, agent_ids, x, y, heading, age) -> bytes:
    """A cmas_msgs/Surroundings stamped ``t`` as plain little-endian CDR, written field by field:
    the same bytes ``serialize_message`` gives (tests/sim/test_sim_wire.py), without building the
    message's Python objects."""
    buffer = bytearray(CDR_LE + b"\0\0")
    buffer.extend(struct.pack("<iI", *stamp_from_seconds(t)))
    _put_string(buffer, frame_id)
    _align(buffer, 4)
    buffer.extend(struct.pack("<I", len(agent_ids)))
    for agent in agent_ids:
        _put_string(buffer, agent)
    for values in (x, y, heading, age):
        _put_doubles(buffer, values)
    return bytes(buffer)


def surroundings_read(data: bytes, ids: bool = False) -> tuple:
    """((stamp sec, nanosec), x, y, heading, age) of a serialized cmas_msgs/Surroundings, read from
    its bytes (any encoding other than plain little-endian CDR is deserialized); with ``ids``, the
    robots' ids (a list of str) follow."""
    if data[:2] != CDR_LE:
        msg = deserialize_message(data, Surroundings)
        x, y, heading, age = (np.asarray(values, dtype=float) for values in (msg.x, msg.y, msg.heading, msg.age))
        named = (list(msg.agent_id),) if ids else ()
        return ((msg.header.stamp.sec, msg.header.stamp.nanosec), x, y, heading, age, *named)
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    at = 8  # body offsets: the frame_id's length
    at = (at + 4 + struct.unpack_from("<I", data, 4 + at)[0] + 3) & ~3  # the agent ids' count
    (count,) = struct.unpack_from("<I", data, 4 + at)
    at += 4
    agents = []
    for _ in range(count):
        (size,) = struct.unpack_from("<I", data, 4 + at)
        if ids:
            agents.append(data[8 + at : 8 + at + size - 1].decode())  # without its NUL
        at = (at + 4 + size + 3) & ~3
    arrays = []
    for _ in range(4):
        at = (at + 3) & ~3
        (n,) = struct.unpack_from("<I", data, 4 + at)
        at += 4
        if n:
            at = (at + 7) & ~7
        arrays.append(np.frombuffer(data, dtype="<f8", count=n, offset=4 + at).astype(float))
        at += 8 * n
    named = (agents,) if ids else ()
    return ((sec, nanosec), arrays[0], arrays[1], arrays[2], arrays[3], *named)
