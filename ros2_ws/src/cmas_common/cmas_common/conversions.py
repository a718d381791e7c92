"""Conversions between ROS messages and plain numbers (headings, stamps).

The arithmetic is :mod:`cmas_common.wire`'s, shared with the ROS-free offline simulators.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time

from cmas_common.wire import planar_quaternion, seconds_from_stamp, stamp_from_seconds, yaw_from_quaternion_components


def yaw_from_quaternion(q) -> float:
    """Heading (rad, in (-pi, pi]) of a planar orientation quaternion (x, y, z, w fields)."""
    return yaw_from_quaternion_components(q.x, q.y, q.z, q.w)


def set_quaternion_from_yaw(q, yaw: float) -> None:
    """Write the planar rotation by ``yaw`` into a geometry_msgs Quaternion."""
    q.x, q.y, q.z, q.w = planar_quaternion(yaw)


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces Time as float seconds."""
    return seconds_from_stamp(stamp.sec, stamp.nanosec)


def time_msg(t: float) -> Time:
    """Float seconds as a builtin_interfaces Time (rounded to the nanosecond)."""
    sec, nanosec = stamp_from_seconds(t)
    return Time(sec=sec, nanosec=nanosec)
