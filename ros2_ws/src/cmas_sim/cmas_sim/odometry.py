"""Wheel-encoder odometry of differential-drive robots (ROS-free).

What a robot's driver computes from its wheel encoders, as ROS 2's ``diff_drive_controller``
does (``Odometry::updateFromPosition`` then ``integrateRungeKutta2``): from each wheel's angle
change over a step, the distance ``ds = r (dl + dr) / 2`` and the turn ``dphi = r (dr - dl) / b``,
integrated at the mid-step heading. It knows nothing of the ground: a wheel that slips turns without
the robot moving, and the odometry drifts from the true pose, as on a real robot.

Vectorised over robots; the heading is unwrapped (it grows by 2 pi per lap).
"""

from __future__ import annotations

import numpy as np

__all__ = ["EncoderOdometry"]


class EncoderOdometry:
    """Every robot's pose integrated from its wheel angles (module docstring).

    ``poses``: (n, 3) start poses (x, y, phi); ``wheel_radius`` and ``wheel_separation`` in m.
    """

    def __init__(self, poses: np.ndarray, wheel_radius: float, wheel_separation: float):
        if not (wheel_radius > 0 and wheel_separation > 0):
            raise ValueError(
                f"encoder odometry: expected a positive wheel radius and separation, got {wheel_radius}, {wheel_separation}"
            )
        self.poses = np.array(poses, dtype=float).reshape(-1, 3)
        self.radius, self.separation = float(wheel_radius), float(wheel_separation)
        self.twist = np.zeros((len(self.poses), 2))  # (v, omega) over the last update
        self._angles: np.ndarray | None = None  # (n, 2) left, right at the last update

    def update(self, wheel_angles: np.ndarray, dt: float) -> None:
        """Integrate to the wheels' (n, 2) angles (rad, left and right) reached ``dt`` s after the
        last update; the first call only takes the encoders' zero."""
        angles = np.array(wheel_angles, dtype=float).reshape(-1, 2)
        if self._angles is None:
            self._angles = angles
            return
        left, right = (angles - self._angles).T
        self._angles = angles
        distance = self.radius * (left + right) / 2.0
        turn = self.radius * (right - left) / self.separation
        mid = self.poses[:, 2] + turn / 2.0
        self.poses[:, 0] += distance * np.cos(mid)
        self.poses[:, 1] += distance * np.sin(mid)
        self.poses[:, 2] += turn
        self.twist = np.column_stack([distance, turn]) / dt
