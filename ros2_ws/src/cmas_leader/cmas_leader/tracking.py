"""Tracking-error kinematics shared by every leader controller (ROS-free).

The reference sample, the tracking error of eq. (13) and the controller interface live here so
that the convex law, the Kanayama baseline, the offline simulator and the leader node all speak
the same types.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one instant: pose (world frame) and the velocities that generate it.

    ``phi`` is unwrapped (continuous over laps); ``omega`` is the true turn rate
    (x'y'' - y'x'')/(x'^2 + y'^2), not eq. (7) of the paper (errata 1).
    """

    x: float
    y: float
    phi: float
    v: float
    omega: float

    @property
    def pose(self) -> np.ndarray:
        return np.array([self.x, self.y, self.phi])


def tracking_error(pose: np.ndarray, ref: ReferenceSample) -> np.ndarray:
    """Eq. (13): e = [e_x, e_y, e_s, e_c] of the robot at ``pose`` = (x, y, phi) against ``ref``.

    e_x, e_y are the position error in the robot's body frame (forward, left);
    e_s = sin(phi_r - phi), e_c = cos(phi_r - phi).
    """
    x, y, phi = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = np.cos(phi), np.sin(phi)
    dx, dy = ref.x - x, ref.y - y
    dphi = ref.phi - phi
    return np.array([c * dx + s * dy, -s * dx + c * dy, np.sin(dphi), np.cos(dphi)])


@dataclass(frozen=True)
class ControlOutput:
    """What a tracking controller decided at one control instant.

    ``v``, ``omega``: the body velocity command (before any actuator saturation).
    ``error``: [e_x, e_y, e_s, e_c] of eq. (13).
    ``u_b``: the feedback part [v_b, omega_b] (v = v_r e_c + v_b, omega = omega_r + omega_b);
    for controllers without that split, the command minus the feedforward.
    ``zeta``: the scheduling vector as measured (before clipping), or an empty array.
    ``zeta_clipped``: True when zeta left the synthesis box and was clipped for the memberships.
    """

    v: float
    omega: float
    error: np.ndarray
    u_b: np.ndarray
    zeta: np.ndarray = field(default_factory=lambda: np.zeros(0))
    zeta_clipped: bool = False


class TrackingController(Protocol):
    """Any leader controller: the convex law, Kanayama, ..."""

    name: str

    def command(self, pose: np.ndarray, ref: ReferenceSample) -> ControlOutput:
        """The command for a robot at ``pose`` = (x, y, phi) tracking ``ref``."""
        ...
