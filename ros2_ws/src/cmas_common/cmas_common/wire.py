"""What a number becomes on its way through a ROS message, as plain arithmetic (ROS-free).

A node never sees the simulator's float time or heading: it sees a stamp in whole nanoseconds
(``sec``, ``nanosec``) and a planar quaternion. The offline simulators apply exactly these
functions, so a clean ROS run and ``cmas offline`` agree bit for bit
(:mod:`cmas_common.conversions` builds the messages from the same functions).
"""

from __future__ import annotations

import math

__all__ = [
    "heading_through_quaternion",
    "planar_quaternion",
    "seconds_from_stamp",
    "stamp_from_seconds",
    "time_through_stamp",
    "yaw_from_quaternion_components",
]


def stamp_from_seconds(t: float) -> tuple[int, int]:
    """Float seconds as a stamp's (sec, nanosec), rounded to the nanosecond."""
    ns = int(round(t * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def seconds_from_stamp(sec: int, nanosec: int) -> float:
    """A stamp's (sec, nanosec) as the float seconds a node computes from it."""
    return sec + 1e-9 * nanosec


def time_through_stamp(t: float) -> float:
    """The time a node reads from a message stamped at ``t``."""
    return seconds_from_stamp(*stamp_from_seconds(t))


def planar_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """The (x, y, z, w) of the rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def yaw_from_quaternion_components(x: float, y: float, z: float, w: float) -> float:
    """Heading (rad, in (-pi, pi]) of a planar orientation quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def heading_through_quaternion(yaw: float) -> float:
    """The wrapped heading a node reads from odometry whose orientation was set from ``yaw``."""
    return yaw_from_quaternion_components(*planar_quaternion(yaw))
