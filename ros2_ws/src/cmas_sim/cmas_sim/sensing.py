"""What the simulator's robots sense of each other, and the contacts it counts (ROS-free).

:class:`RangeSensor` is a simulated range sensor per robot: at each control step, every other
robot whose centre is within ``sensing_range`` of the robot's, by its true pose, is reported with
its centre and heading. It can be impaired like a network: ``delay`` (s, a whole number of control
steps: what is reported is the pose of that long ago) and ``loss`` (the probability that a robot's
reading of another is not refreshed at a step, seeded: the last reading is reported again, older).
Each reading carries its age at the step, so a filter's margin can grow with it.

:class:`ContactMonitor` watches the true poses at each control step: the smallest distance
between two robots' centres (with when and which pair), the contacts (two centres closer than
``footprint``; one per pair and episode) and the steps any pair spends in contact, and the same
against static circular obstacles (a centre closer than r + footprint / 2). In a team of robots
of different footprints, i and j touch at (f_i + f_j) / 2, and the smallest gap between two
bodies (centre distance minus that) is kept with its time and pair.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["ContactMonitor", "RangeSensor", "Reading"]


@dataclass(frozen=True)
class Reading:
    """What one robot senses at a step: the indices of the robots within range and, for each,
    the centre, heading and age (s) of the reading."""

    index: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    age: np.ndarray


class RangeSensor:
    """Every robot's range sensor over a team of ``n`` robots (module docstring)."""

    def __init__(self, n: int, sensing_range: float, period: float, delay: float = 0.0, loss: float = 0.0, seed=0):
        if not (sensing_range > 0 and period > 0 and delay >= 0 and 0 <= loss < 1):
            raise ValueError(
                f"sensing: expected range > 0, period > 0, delay >= 0 and 0 <= loss < 1, got "
                f"{sensing_range}, {period}, {delay}, {loss}"
            )
        self.n, self.range, self.period, self.loss = n, float(sensing_range), float(period), float(loss)
        self.lag = int(round(delay / period))
        if abs(self.lag * period - delay) > 1e-9:
            raise ValueError(f"sensing_delay: expected a whole number of control periods ({period:g} s), got {delay:g}")
        self.rng = np.random.default_rng(seed)
        self.history: list[np.ndarray] = []  # the last lag + 1 steps' true poses
        self.seen = np.full((n, n, 3), np.nan)  # what robot a last read of robot b
        self.seen_at = np.full((n, n), -math.inf)  # when that reading was taken (s)

    def read(self, t: float, poses: np.ndarray) -> list[Reading]:
        """Every robot's reading at time ``t`` of the team at true ``poses`` (n, 3)."""
        self.history.append(np.array(poses, dtype=float))
        del self.history[: -self.lag - 1]
        if len(self.history) > self.lag:
            old = self.history[0]
            fresh = (
                np.ones((self.n, self.n), dtype=bool)
                if self.loss == 0
                else self.rng.random((self.n, self.n)) >= self.loss
            )
            np.fill_diagonal(fresh, False)
            self.seen[fresh] = np.broadcast_to(old[None, :, :], (self.n, self.n, 3))[fresh]
            self.seen_at[fresh] = t - self.lag * self.period
        now = np.asarray(poses, dtype=float)
        dx = self.seen[:, :, 0] - now[:, None, 0]
        dy = self.seen[:, :, 1] - now[:, None, 1]
        within = np.hypot(dx, dy) <= self.range  # NaN (never seen): False
        readings = []
        for a in range(self.n):
            (index,) = np.nonzero(within[a])
            seen = self.seen[a, index]
            readings.append(Reading(index, seen[:, 0], seen[:, 1], seen[:, 2], t - self.seen_at[a, index]))
        return readings


class ContactMonitor:
    """The closest approach and the contacts of a team, from its true poses (module docstring)."""

    def __init__(self, n: int, footprint: float | Sequence[float], obstacles: Sequence[Sequence[float]] = ()):
        """``footprint``: m, every robot's diameter, or one per robot (a team of different robots:
        i and j touch when their centres are closer than (f_i + f_j) / 2)."""
        each = np.broadcast_to(np.asarray(footprint, dtype=float), (n,))
        self.mixed = np.ndim(footprint) > 0  # one per robot: then the closest bodies are reported too
        self.footprint: float | list[float] = each.tolist() if self.mixed else float(np.asarray(footprint))
        self.obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        self.pair_i, self.pair_j = np.triu_indices(n, 1)
        self._touching = (each[self.pair_i] + each[self.pair_j]) / 2  # centre distance of a contact, per pair
        self._radius = each[:, None] / 2
        self.min_gap = math.inf  # m, the smallest distance between two robots' bodies
        self.min_gap_time: float | None = None
        self.min_gap_pair: tuple[int, int] | None = None
        self.in_contact = np.zeros(len(self.pair_i), dtype=bool)
        self.on_obstacle = np.zeros((n, len(self.obstacles)), dtype=bool)
        self.min_distance = math.inf
        self.min_distance_time: float | None = None
        self.min_distance_pair: tuple[int, int] | None = None
        self.collisions = 0
        self.contact_steps = 0
        self.obstacle_collisions = 0
        self.min_obstacle_clearance = math.inf  # centre to the obstacle's edge, minus footprint / 2

    def update(self, t: float, poses: np.ndarray) -> None:
        """Account for the team at true ``poses`` (n, 3) at time ``t``."""
        xy = np.asarray(poses, dtype=float)[:, :2]
        if len(self.pair_i):
            d = np.hypot(*(xy[self.pair_i] - xy[self.pair_j]).T)
            k = int(np.argmin(d))
            if d[k] < self.min_distance:
                self.min_distance, self.min_distance_time = float(d[k]), t
                self.min_distance_pair = (int(self.pair_i[k]), int(self.pair_j[k]))
            contact = d < self._touching
            if self.mixed:
                gaps = d - self._touching
                g = int(np.argmin(gaps))
                if gaps[g] < self.min_gap:
                    self.min_gap, self.min_gap_time = float(gaps[g]), t
                    self.min_gap_pair = (int(self.pair_i[g]), int(self.pair_j[g]))
            self.collisions += int(np.count_nonzero(contact & ~self.in_contact))
            self.contact_steps += int(np.count_nonzero(contact))
            self.in_contact = contact
        if len(self.obstacles):
            gap = np.hypot(*(xy[:, None, :] - self.obstacles[None, :, :2]).transpose(2, 0, 1))
            clearance = gap - self.obstacles[None, :, 2] - self._radius
            self.min_obstacle_clearance = min(self.min_obstacle_clearance, float(clearance.min()))
            touching = clearance < 0
            self.obstacle_collisions += int(np.count_nonzero(touching & ~self.on_obstacle))
            self.on_obstacle = touching

    def as_dict(self, robots: Sequence[str]) -> dict:
        pair = self.min_distance_pair
        return {
            "footprint": self.footprint,
            "obstacles": self.obstacles.tolist(),
            "min_distance": None if math.isinf(self.min_distance) else self.min_distance,
            "min_distance_time": self.min_distance_time,
            "min_distance_pair": None if pair is None else [robots[pair[0]], robots[pair[1]]],
            "collisions": self.collisions,
            "contact_steps": self.contact_steps,
            "obstacle_collisions": self.obstacle_collisions,
            "min_obstacle_clearance": None if math.isinf(self.min_obstacle_clearance) else self.min_obstacle_clearance,
            **(self._gaps(robots) if self.mixed else {}),
        }

    def _gaps(self, robots: Sequence[str]) -> dict:
        """The closest bodies of a team of different robots: centre distance minus (f_i + f_j) / 2."""
        pair = self.min_gap_pair
        return {
            "min_gap": None if math.isinf(self.min_gap) else self.min_gap,
            "min_gap_time": self.min_gap_time,
            "min_gap_pair": None if pair is None else [robots[pair[0]], robots[pair[1]]],
        }
