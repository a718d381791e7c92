"""A range scan as obstacles for the safety filter (cmas_common.scan): circles that cover every
valid return and no gap, few enough for the QP, and a robot kept off a wall it only sees."""

import math

import numpy as np
import pytest

from cmas_common.actuators import ActuatorLimits
from cmas_common.safety import SafetyFilter
from cmas_common.scan import scan_circles, scan_points, to_world

BURGER = ActuatorLimits(0.22, 2.84)
BEAMS = 360
INCREMENT = 2 * math.pi / BEAMS  # the Burger's LDS-01: 360 beams, 0.12-3.5 m
RANGE_MIN, RANGE_MAX = 0.12, 3.5


def wall_scan(pose, wall_x=1.0):
    """The ranges a scan at ``pose`` returns off the wall x = wall_x (inf where it sees nothing)."""
    x, _, phi = pose
    angles = phi + INCREMENT * np.arange(BEAMS)
    with np.errstate(divide="ignore"):
        r = (wall_x - x) / np.cos(angles)
    return np.where((r > 0) & (r <= RANGE_MAX), r, np.inf)


def covered(points, circles):
    d = np.hypot(points[:, None, 0] - circles[None, :, 0], points[:, None, 1] - circles[None, :, 1])
    return (d <= circles[None, :, 2] + 1e-12).any(axis=1)


def test_every_valid_return_is_inside_a_small_circle():
    ranges = wall_scan((0.0, 0.0, 0.0))
    ranges[10:15] = np.nan  # a few bad returns
    ranges[20] = 0.05  # below range_min
    circles = scan_circles(0.0, INCREMENT, ranges, RANGE_MIN, RANGE_MAX, piece=0.15, limit=100)
    points = scan_points(0.0, INCREMENT, ranges, RANGE_MIN, RANGE_MAX)
    points = points[np.isfinite(points[:, 0])]
    assert len(points) > 100 and covered(points, circles).all()
    assert np.all(circles[:, 2] <= 0.15) and len(circles) < len(points) / 2
    assert np.all(circles[:, 0] <= 1.0 + 1e-12) and np.all(circles[:, 0] + circles[:, 2] >= 1.0 - 1e-12)


def test_a_gap_between_two_objects_stays_open_and_the_nearest_are_kept():
    ranges = np.full(BEAMS, np.inf)
    ranges[0:10] = 1.0  # an object straight ahead, 1 m
    ranges[30:40] = 2.0  # another 30 degrees to the left, 2 m
    circles = scan_circles(0.0, INCREMENT, ranges, RANGE_MIN, RANGE_MAX)
    between = np.array([[1.5 * math.cos(math.radians(20)), 1.5 * math.sin(math.radians(20))]])
    assert not covered(between, circles).any()
    nearest = scan_circles(0.0, INCREMENT, ranges, RANGE_MIN, RANGE_MAX, limit=1)
    assert len(nearest) == 1 and math.hypot(*nearest[0, :2]) < 1.1
    nothing = scan_circles(0.0, INCREMENT, np.full(BEAMS, np.inf), RANGE_MIN, RANGE_MAX)
    assert nothing.shape == (0, 3)
    with pytest.raises(ValueError, match="limit >= 1"):
        scan_circles(0.0, INCREMENT, ranges, RANGE_MIN, RANGE_MAX, limit=0)


def test_circles_go_to_the_world_about_the_pose_and_the_sensor():
    circles = np.array([[1.0, 0.0, 0.1]])
    world = to_world(circles, (2.0, 3.0, math.pi / 2), sensor_offset=(0.1, 0.0, math.pi / 2))
    np.testing.assert_allclose(world, [[2.0 - 1.0, 3.0 + 0.1, 0.1]], atol=1e-12)


@pytest.mark.parametrize("sensing", [True, False])
def test_a_robot_driven_at_a_wall_it_only_scans_stays_off_it(sensing):
    f = SafetyFilter(BURGER, 0.3, body_radius=0.089)
    pose = np.array([0.0, 0.0, 0.3])
    closest, named, most = np.inf, 0, 0
    for _ in range(600):
        circles = scan_circles(-0.0, INCREMENT, wall_scan(pose), RANGE_MIN, RANGE_MAX)
        sensed = to_world(circles, pose) if sensing else None
        result = f.filter(pose, 0.22, 0.0, sensed=sensed)
        named += any(name.startswith("sensed") for name in result.active)
        most = max(most, len(circles))
        half = 0.5 * result.omega * 0.02
        chord = result.v * 0.02 * np.sinc(half / np.pi)
        pose = pose + [chord * math.cos(pose[2] + half), chord * math.sin(pose[2] + half), 2 * half]
        closest = min(closest, 1.0 - pose[0])
    assert (closest >= 0.089) == sensing, f"{closest:.3f} m"
    assert most <= 16 and (named > 0) == sensing
