"""The simulated robots' frames as REP 105 names them, and their transforms on /tf and /tf_static.

Each robot's odometry is stamped in ``<robot>/odom`` with child ``<robot>/base_footprint``. The
team's ``/tf`` carries one tf2_msgs/TFMessage per control step with every robot's
``<robot>/odom -> <robot>/base_footprint`` (its odometry's pose) and its wheel joints
(``<robot>/base_link -> <robot>/wheel_{left,right}_link``, turned by the wheels' angles); and
``/tf_static`` (transient local, as tf2 expects) once ``world_frame -> <robot>/odom`` for every
robot (the identity, since the simulator's odometry starts at the robot's pose in the world frame,
on both backends) and the fixed joints of its URDF (:func:`cmas_sim.burger.burger_urdf`). With no
``robot_state_publisher`` among the wheels, this is what it would publish (:class:`TeamFrames`).
QoS as tf2's broadcasters (:data:`cmas_common.qos.TF_QOS`, :data:`cmas_common.qos.TF_STATIC_QOS`;
:func:`static_transforms_publisher`).

Robots outside cmas (``cmas run --external-robots``) get only ``world_frame -> <robot>/odom``, at
their odometry frames' origins in the world (:func:`odometry_origins`): their drivers publish
``odom -> base`` on /tf themselves, and their own ``robot_state_publisher`` the URDF's joints.

:class:`TransformsWire` writes a TFMessage of fixed frames into CDR bytes, as
:class:`cmas_common.cdr.OdometryWire` writes an odometry; :func:`transforms_message` builds the
same message (the slow path, and the static transforms).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from tf2_msgs.msg import TFMessage

from cmas_common.cdr import CDR_LE, marker_offsets
from cmas_common.conversions import set_quaternion_from_yaw, time_msg
from cmas_common.publishers import CountingPublisher
from cmas_common.qos import TF_STATIC_QOS
from cmas_common.wire import planar_quaternion, stamp_from_seconds
from cmas_sim.burger import Burger

#: A transform: translation x, y, z, then the rotation's quaternion qx, qy, qz, qw.
Transform = tuple[float, float, float, float, float, float, float]

__all__ = [
    "TeamFrames",
    "Transform",
    "TransformsWire",
    "base_frame",
    "odom_frame",
    "odometry_message",
    "odometry_origins",
    "static_transforms_publisher",
    "transforms_message",
]


def odom_frame(robot: str) -> str:
    return f"{robot}/odom"


def base_frame(robot: str) -> str:
    return f"{robot}/base_footprint"


def link_frame(robot: str, link: str) -> str:
    """A link of the robot's URDF (its names prefixed with the robot's id)."""
    return f"{robot}/{link}"


def planar(x: float, y: float, yaw: float) -> Transform:
    """The transform to a planar pose (x, y, heading yaw)."""
    return (x, y, 0.0, *planar_quaternion(yaw))


def origin_transforms(
    world_frame: str, odom_frames: Sequence[str], origins: Sequence[Sequence[float]]
) -> tuple[list[tuple[str, str]], list[Transform]]:
    """The (parent, child) pairs ``world_frame -> odom frame`` and their transforms, each odometry
    frame's origin (x, y, yaw) in the world frame."""
    return [(world_frame, frame) for frame in odom_frames], [planar(*origin) for origin in origins]


def about_y(origin: Sequence[float], angle: float) -> Transform:
    """The transform of a joint at ``origin`` turned by ``angle`` about its y axis (a wheel's)."""
    return (origin[0], origin[1], origin[2], 0.0, math.sin(angle / 2.0), 0.0, math.cos(angle / 2.0))


class TeamFrames:
    """Every robot's frames and transforms (module docstring): the (parent, child) pairs of /tf
    and /tf_static and their transforms."""

    def __init__(self, robots: Sequence[str], world_frame: str, body: Burger | None = None):
        self.robots, self.body = list(robots), body or Burger()
        wheels = [
            (link_frame(r, "base_link"), link_frame(r, f"wheel_{side}_link"))
            for r in robots
            for side in ("left", "right")
        ]
        self.dynamic_pairs = [(odom_frame(r), base_frame(r)) for r in robots] + wheels
        # the simulator's odometry starts at the robot's pose in the world frame: the identity
        self.static_pairs, self.origins = origin_transforms(
            world_frame, [odom_frame(r) for r in robots], [(0, 0, 0)] * len(robots)
        )
        self.static_pairs += [(base_frame(r), link_frame(r, "base_link")) for r in robots]
        self.static_pairs += [(link_frame(r, "base_link"), link_frame(r, "caster_back_link")) for r in robots]

    def dynamic(self, poses: Sequence[Sequence[float]], wheel_angles: Sequence[Sequence[float]]) -> list[Transform]:
        """/tf's transforms: each robot's odometry pose (x, y, yaw), then each wheel's angle."""
        origins = self.body.wheel_origins()
        wheels = [about_y(origins[side], a) for pair in wheel_angles for side, a in zip(("left", "right"), pair)]
        return [planar(*pose) for pose in poses] + wheels

    def static(self) -> list[Transform]:
        """/tf_static's transforms: world -> odom, footprint -> base_link, base_link -> caster."""
        n = len(self.robots)
        base = (0.0, 0.0, self.body.base_link_height, 0.0, 0.0, 0.0, 1.0)
        caster = (*self.body.caster_origin, 0.0, 0.0, 0.0, 1.0)
        return self.origins + [base] * n + [caster] * n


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


def transforms_message(t: float, pairs: Sequence[tuple[str, str]], transforms: Sequence[Transform]) -> TFMessage:
    """A TFMessage stamped ``t`` of each (parent, child) pair with its transform."""
    stamp = time_msg(t)
    message = TFMessage()
    for (parent, child), (x, y, z, qx, qy, qz, qw) in zip(pairs, transforms, strict=True):
        transform = TransformStamped()
        transform.header.stamp, transform.header.frame_id, transform.child_frame_id = stamp, parent, child
        translation, rotation = transform.transform.translation, transform.transform.rotation
        translation.x, translation.y, translation.z = float(x), float(y), float(z)
        rotation.x, rotation.y, rotation.z, rotation.w = float(qx), float(qy), float(qz), float(qw)
        message.transforms.append(transform)
    return message


def odometry_origins(
    t: float, world_frame: str, odom_frames: Sequence[str], origins: Sequence[Sequence[float]]
) -> TFMessage:
    """/tf_static's ``world_frame -> odom frame`` of robots outside cmas, stamped ``t``: each at its
    odometry frame's origin (x, y, yaw) in the world frame (``odom_origin``)."""
    return transforms_message(t, *origin_transforms(world_frame, odom_frames, origins))


def static_transforms_publisher(node) -> CountingPublisher:
    """A publisher on ``/tf_static`` with tf2's static broadcaster's QoS (:data:`TF_STATIC_QOS`)."""
    return CountingPublisher(node, TFMessage, "/tf_static", TF_STATIC_QOS)


class TransformsWire:
    """A TFMessage of fixed (parent, child) pairs as CDR bytes: each transform's stamp,
    translation and rotation written at offsets located once by serializing marker values."""

    def __init__(self, pairs: Sequence[tuple[str, str]]):
        self.pairs = list(pairs)
        identity = [planar(0.0, 0.0, 0.0)] * len(self.pairs)
        probe = transforms_message(0.0, self.pairs, identity)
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
        self.template = serialize_message(transforms_message(0.0, self.pairs, identity))

    def encode(self, t: float, transforms: Sequence[Transform]) -> bytes:
        """The serialized TFMessage stamped ``t`` with each pair's transform."""
        buf = bytearray(self.template)
        stamp = stamp_from_seconds(t)
        for stamp_at, pose_at, transform in zip(self.stamp_at, self.pose_at, transforms, strict=True):
            struct.pack_into("<iI", buf, stamp_at, *stamp)
            struct.pack_into("<7d", buf, pose_at, *transform)
        return bytes(buf)
