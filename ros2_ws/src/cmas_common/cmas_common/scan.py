"""A range scan as obstacles for the safety filter (ROS-free).

A ``sensor_msgs/LaserScan`` gives ranges r_k at angles angle_min + k angle_increment in the
sensor's frame. :func:`scan_circles` turns it into a few circles (x, y, radius) that cover every
valid return, so the filter's QP stays small: the returns are split into clusters where two
neighbouring returns are farther apart than ``gap`` (or an invalid one lies between), each cluster
is cut into pieces no longer than ``piece`` m along it, and each piece is covered by the circle
about its points' mean through its farthest point. Only the ``limit`` nearest circles are kept.
A return is valid when finite and within [range_min, range_max] (a LaserScan reports "nothing"
as inf, NaN or a value outside them). :func:`to_world` places circles of the robot's frame
about its pose, for :meth:`cmas_common.safety.SafetyFilter.filter`'s ``sensed`` circles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["scan_circles", "scan_points", "to_world"]


def scan_points(angle_min: float, angle_increment: float, ranges, range_min: float, range_max: float) -> np.ndarray:
    """(K, 2) the valid returns in the sensor's frame, in scan order; NaN rows where a return is
    invalid (so that a gap in the scan stays a gap)."""
    r = np.asarray(ranges, dtype=float).reshape(-1)
    angles = angle_min + angle_increment * np.arange(len(r))
    valid = np.isfinite(r) & (r >= range_min) & (r <= range_max)
    r = np.where(valid, r, np.nan)
    return np.column_stack([r * np.cos(angles), r * np.sin(angles)])


def scan_circles(
    angle_min: float,
    angle_increment: float,
    ranges,
    range_min: float,
    range_max: float,
    *,
    gap: float = 0.1,
    piece: float = 0.15,
    limit: int = 16,
) -> np.ndarray:
    """(C, 3) circles (x, y, radius) in the sensor's frame covering every valid return (module
    docstring), at most ``limit``, the nearest first; (0, 3) when nothing valid is seen."""
    if gap <= 0 or piece <= 0 or limit < 1:
        raise ValueError(f"scan_circles: expected gap > 0, piece > 0, limit >= 1, got {gap}, {piece}, {limit}")
    points = scan_points(angle_min, angle_increment, ranges, range_min, range_max)
    valid = np.isfinite(points[:, 0])
    if not valid.any():
        return np.zeros((0, 3))
    step = np.hypot(*np.diff(points, axis=0).T)  # NaN across an invalid return
    breaks = ~(step <= gap)  # a new cluster after index k
    along = np.concatenate([[0.0], np.cumsum(np.where(breaks, 0.0, step))])
    cluster = np.concatenate([[0], np.cumsum(breaks)])
    points, cluster, along = points[valid], cluster[valid], along[valid]
    first = np.full(cluster[-1] + 1, np.inf)
    np.minimum.at(first, cluster, along)
    part = np.floor((along - first[cluster]) / piece).astype(int)
    label = cluster * (int(part.max()) + 1) + part
    circles = [_cover(points[label == key]) for key in np.unique(label)]
    out = np.array(circles, dtype=float)
    clearance = np.hypot(out[:, 0], out[:, 1]) - out[:, 2]
    return out[np.argsort(clearance, kind="stable")[:limit]]


def _cover(points: np.ndarray) -> tuple[float, float, float]:
    """The circle about the points' mean through the farthest of them."""
    centre = points.mean(axis=0)
    return float(centre[0]), float(centre[1]), float(np.max(np.hypot(*(points - centre).T)))


def to_world(circles, pose: Sequence[float], sensor_offset: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """(C, 3) ``circles`` of the sensor's frame in the world, for a robot at ``pose`` = (x, y,
    phi) with its sensor at ``sensor_offset`` = (x, y, yaw) in the robot's frame."""
    circles = np.asarray(circles, dtype=float).reshape(-1, 3)
    x, y, phi = (float(c) for c in pose)
    sx, sy, yaw = (float(c) for c in sensor_offset)
    c, s = math.cos(phi), math.sin(phi)
    ox, oy = x + c * sx - s * sy, y + s * sx + c * sy
    c2, s2 = math.cos(phi + yaw), math.sin(phi + yaw)
    return np.column_stack(
        [ox + c2 * circles[:, 0] - s2 * circles[:, 1], oy + s2 * circles[:, 0] + c2 * circles[:, 1], circles[:, 2]]
    )
