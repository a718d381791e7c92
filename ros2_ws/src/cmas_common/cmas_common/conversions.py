"""Conversions between ROS messages and plain numbers (headings, stamps).

The arithmetic is :mod:`cmas_common.wire`'s, shared with the ROS-free offline simulators.
"""

from __future__ import annotations

import math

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


def pose_in_world(origin: tuple[float, float, float], x: float, y: float, yaw: float) -> tuple[float, float, float]:
    """A pose ``(x, y, yaw)`` given in a robot's odometry frame, in the world frame, for an odometry
    frame whose origin sits at ``origin`` = (x0, y0, yaw0) in the world (REP 105: ``<robot>/odom``
    is fixed in the world, and a real robot's odometry starts at its own origin): rotate by yaw0,
    then translate. The heading is not wrapped (the agent unwraps it)."""
    x0, y0, yaw0 = origin
    c, s = math.cos(yaw0), math.sin(yaw0)
    return x0 + c * x - s * y, y0 + s * x + c * y, yaw0 + yaw


def seconds_since(stamp, origin_ns: int) -> float:
    """A builtin_interfaces Time as float seconds after ``origin_ns`` (ns of the same clock),
    computed in whole nanoseconds first: wall-clock stamps (1.7e9 s) keep their nanoseconds.
    With ``origin_ns`` 0 it is :func:`stamp_seconds`, bit for bit."""
    return seconds_after(stamp.sec, stamp.nanosec, origin_ns)


def seconds_after(sec: int, nanosec: int, origin_ns: int) -> float:
    """:func:`seconds_since` of a stamp given as its two fields (a stamp read from raw bytes)."""
    if origin_ns == 0:
        return seconds_from_stamp(sec, nanosec)
    sec, nanosec = divmod(sec * 1_000_000_000 + nanosec - origin_ns, 1_000_000_000)
    return seconds_from_stamp(sec, nanosec)
