"""The simulated robots' frames as REP 105 names them, and their transforms on /tf and /tf_static.

Each robot's odometry is stamped in ``<robot>/odom`` with child ``<robot>/base_footprint``; the
team's ``/tf`` carries one tf2_msgs/TFMessage per control step with every robot's
``<robot>/odom -> <robot>/base_footprint`` (its odometry's pose), and ``/tf_static`` (transient
local, as tf2 expects) once ``world_frame -> <robot>/odom`` for every robot: the identity, since
the simulator's odometry starts at the robot's pose in the world frame (both backends). QoS as
tf2's broadcasters: /tf reliable, volatile, keep-last 100; /tf_static reliable, transient local,
keep-last 1.

:class:`TransformsWire` writes a TFMessage of fixed frames into CDR bytes, as
:class:`cmas_common.cdr.OdometryWire` writes an odometry; :func:`transforms_message` builds the
same message (the slow path, and the static transforms).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from tf2_msgs.msg import TFMessage

from cmas_common.cdr import CDR_LE, marker_offsets
from cmas_common.conversions import set_quaternion_from_yaw, time_msg
from cmas_common.wire import planar_quaternion, stamp_from_seconds

__all__ = [
    "TF_QOS",
    "TF_STATIC_QOS",
    "TransformsWire",
    "base_frame",
    "odom_frame",
    "odometry_message",
    "transforms_message",
]

TF_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
TF_STATIC_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def odom_frame(robot: str) -> str:
    return f"{robot}/odom"


def base_frame(robot: str) -> str:
    return f"{robot}/base_footprint"


def odometry_message(t: float, frames: tuple[str, str], pose: Sequence[float], twist: Sequence[float]) -> Odometry:
    """An odometry stamped ``t`` in ``frames`` (frame, child) at the planar ``pose`` (x, y, yaw),
    moving at the body ``twist`` (v, omega)."""
    odom = Odometry()
    odom.header.stamp = time_msg(t)
    odom.header.frame_id, odom.child_frame_id = frames
    odom.pose.pose.position.x, odom.pose.pose.position.y = float(pose[0]), float(pose[1])
    set_quaternion_from_yaw(odom.pose.pose.orientation, float(pose[2]))
    odom.twist.twist.linear.x, odom.twist.twist.angular.z = float(twist[0]), float(twist[1])
    return odom


def transforms_message(t: float, pairs: Sequence[tuple[str, str]], poses: Sequence[Sequence[float]]) -> TFMessage:
    """A TFMessage stamped ``t`` of each (parent, child) pair at its planar pose (x, y, yaw)."""
    stamp = time_msg(t)
    message = TFMessage()
    for (parent, child), (x, y, yaw) in zip(pairs, poses, strict=True):
        transform = TransformStamped()
        transform.header.stamp, transform.header.frame_id, transform.child_frame_id = stamp, parent, child
        transform.transform.translation.x, transform.transform.translation.y = float(x), float(y)
        set_quaternion_from_yaw(transform.transform.rotation, float(yaw))
        message.transforms.append(transform)
    return message


class TransformsWire:
    """A TFMessage of fixed (parent, child) pairs as CDR bytes: each transform's stamp,
    translation and rotation written at offsets located once by serializing marker values."""

    def __init__(self, pairs: Sequence[tuple[str, str]]):
        self.pairs = list(pairs)
        probe = transforms_message(0.0, self.pairs, [(0.0, 0.0, 0.0)] * len(self.pairs))
        markers = {}
        for i, transform in enumerate(probe.transforms):
            transform.header.stamp = Time(sec=0x5A3C0000 + i)  # its own (transforms_message shares one)
            transform.transform.translation.x = 1000.0 + i + 1 / 3
            markers[f"sec{i}"], markers[f"x{i}"] = (
                struct.pack("<i", 0x5A3C0000 + i),
                struct.pack("<d", 1000.0 + i + 1 / 3),
            )
        data = serialize_message(probe)
        at = marker_offsets(data, markers)
        if data[:2] != CDR_LE:
            raise ValueError(f"TFMessage: unexpected encoding {data[:2]!r}")
        self.stamp_at = [at[f"sec{i}"] for i in range(len(self.pairs))]
        self.pose_at = [at[f"x{i}"] for i in range(len(self.pairs))]  # x, y, z, then qx, qy, qz, qw
        self.template = serialize_message(transforms_message(0.0, self.pairs, [(0.0, 0.0, 0.0)] * len(self.pairs)))

    def encode(self, t: float, poses: Sequence[Sequence[float]]) -> bytes:
        """The serialized TFMessage stamped ``t`` with each pair at its (x, y, yaw)."""
        buf = bytearray(self.template)
        stamp = stamp_from_seconds(t)
        for stamp_at, pose_at, (x, y, yaw) in zip(self.stamp_at, self.pose_at, poses, strict=True):
            struct.pack_into("<iI", buf, stamp_at, *stamp)
            struct.pack_into("<7d", buf, pose_at, x, y, 0.0, *planar_quaternion(yaw))
        return bytes(buf)
