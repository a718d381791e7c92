"""The messages' arithmetic (cmas_common.wire) is the one the ROS conversions use."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmas_common.wire import (
    heading_through_quaternion,
    planar_quaternion,
    seconds_from_stamp,
    stamp_from_seconds,
    time_through_stamp,
)


@pytest.mark.parametrize("t", [0.0, 0.02, 1.0 / 3.0, 15.000000000499, 86_400.123456789])
def test_a_stamp_keeps_whole_nanoseconds(t):
    sec, nanosec = stamp_from_seconds(t)
    assert 0 <= nanosec < 1_000_000_000 and sec == int(t)
    assert abs(time_through_stamp(t) - t) <= 0.5e-9 + 1e-15 * t
    assert time_through_stamp(t) == seconds_from_stamp(sec, nanosec)


def test_a_heading_through_a_quaternion_is_wrapped_and_otherwise_unchanged():
    for phi in np.linspace(-20.0, 20.0, 4001):
        seen = heading_through_quaternion(float(phi))
        assert -math.pi < seen <= math.pi
        assert abs(math.remainder(seen - phi, 2 * math.pi)) < 1e-14
    x, y, z, w = planar_quaternion(1.0)
    assert (x, y) == (0.0, 0.0) and z * z + w * w == pytest.approx(1.0, abs=1e-16)


@pytest.mark.ros
def test_the_message_conversions_are_the_wire_arithmetic():
    from geometry_msgs.msg import Quaternion

    from cmas_common.conversions import set_quaternion_from_yaw, stamp_seconds, time_msg, yaw_from_quaternion

    q = Quaternion()
    for phi in (-3.0, 0.1, 2.9, 7.5):
        set_quaternion_from_yaw(q, phi)
        assert yaw_from_quaternion(q) == heading_through_quaternion(phi)
    for t in (0.02, 12.34, 1e5 + 1e-9):
        assert stamp_seconds(time_msg(t)) == time_through_stamp(t)
