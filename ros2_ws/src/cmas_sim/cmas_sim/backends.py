"""The simulator's backends: what moves the robots (ROS-free).

A backend holds a team's robots and is stepped one physics step at a time with every robot's
(saturated, disturbed) command; it gives their true poses (heading unwrapped) and body twists,
their ``odometry`` (what each robot's driver would publish) and their wheels' angles (for the
robots' URDF on /tf; the kinematic unicycles' wheels roll without slipping).

- ``kinematic``: :class:`KinematicTeam`, ideal unicycles (eq. (4), RK4): the command is the
  motion and the odometry is the truth.
- ``mujoco``: :class:`cmas_sim.mujoco_robots.MujocoTeam`, TurtleBot3 Burger-like robots in one
  MuJoCo model; the odometry is integrated from the wheel encoders and drifts when they slip.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from cmas_sim.burger import Burger
from cmas_sim.kinematics import rk4_step

__all__ = ["SIMULATORS", "KinematicTeam", "Odometry", "Team", "make_team"]

#: The backends, by the name a scenario's ``simulator:`` and ``cmas run --simulator`` give.
SIMULATORS = ("kinematic", "mujoco")


class Odometry(Protocol):
    """What the robots' drivers estimate: (n, 3) poses and (n, 2) body twists (v, omega)."""

    poses: np.ndarray
    twist: np.ndarray


class Team(Protocol):
    """A backend's robots (module docstring)."""

    @property
    def poses(self) -> np.ndarray: ...

    @property
    def twist(self) -> np.ndarray: ...

    @property
    def odometry(self) -> Odometry: ...

    def step(self, v: np.ndarray, omega: np.ndarray) -> None: ...

    def wheel_angles(self) -> np.ndarray: ...


class KinematicTeam:
    """Ideal unicycles, ``dt`` s a step (RK4, command held): their odometry is their truth, and
    their twist the command they were given."""

    def __init__(self, poses: np.ndarray, dt: float, body: Burger | None = None):
        self.poses = np.array(poses, dtype=float).reshape(-1, 3)
        self.twist = np.zeros((len(self.poses), 2))
        self.dt = dt
        self.body = body or Burger()  # only the wheels' geometry: for their angles
        self._wheels = np.zeros((len(self.poses), 2))

    @property
    def odometry(self) -> KinematicTeam:
        return self

    def step(self, v: np.ndarray, omega: np.ndarray) -> None:
        self.poses = rk4_step(self.poses, v, omega, self.dt)
        self.twist = np.column_stack([v, omega])
        self._wheels += np.column_stack(self.body.wheel_speeds(v, omega)) * self.dt

    def wheel_angles(self) -> np.ndarray:
        """(n, 2) wheel angles (rad, left and right) of wheels that roll without slipping."""
        return self._wheels


def make_team(simulator: str, poses: np.ndarray, dt: float, friction: float = 1.0) -> Team:
    """The backend named ``simulator`` (one of :data:`SIMULATORS`) for robots starting at
    ``poses`` (n, 3), stepped ``dt`` s at a time; ``friction``: the wheels' on the floor (mujoco)."""
    if simulator == "kinematic":
        return KinematicTeam(poses, dt)
    if simulator == "mujoco":
        from cmas_sim.mujoco_robots import MujocoTeam  # noqa: PLC0415 (MuJoCo loads only when asked for)

        return MujocoTeam(poses, dt, Burger(friction=friction))
    raise ValueError(f"simulator: expected one of {', '.join(SIMULATORS)}, got {simulator!r}")
