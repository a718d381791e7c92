"""Conversions between ROS messages and plain numbers (headings, stamps)."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time


def yaw_from_quaternion(q) -> float:
    """Heading (rad, in (-pi, pi]) of a planar orientation quaternion (x, y, z, w fields)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def set_quaternion_from_yaw(q, yaw: float) -> None:
    """Write the planar rotation by ``yaw`` into a geometry_msgs Quaternion."""
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces Time as float seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def time_msg(t: float) -> Time:
    """Float seconds as a builtin_interfaces Time (rounded to the nanosecond)."""
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
