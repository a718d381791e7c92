"""An agent's safety filter with what it last sensed and what it did (ROS-free).

:class:`SafetyLayer` holds one robot's :class:`~cmas_common.safety.SafetyFilter` (inside a
:class:`~cmas_common.safety.DeadlockBreaker` for a follower, if asked), the last report of the
robots around it (:meth:`SafetyLayer.sense`: ids, centres, headings and the age of each at the
report's stamp; a simulator's range sensor) or the last state heard from each other robot
(:meth:`SafetyLayer.hear`: robots outside cmas, whose states are on the network), the circles a
range scan shows (:meth:`SafetyLayer.scan`), and the filter's activity: the steps it filtered,
changed, could not satisfy, and its largest change. In a team of robots of different sizes and
limits (:class:`TeamBodies`) each robot sensed is known by its id. The agent node calls
:meth:`SafetyLayer.apply` as the last thing before a command is sent; the age of each robot
sensed is its age at the report (or its state's stamp) plus the time since.
:func:`safety_layer_from_parameters` builds an agent's layer from its ``safety.*`` parameters
(the agent node's, and the replay check's of a recorded run).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.safety import DeadlockBreaker, SafetyFilter

__all__ = ["SafetyActivity", "SafetyLayer", "SafetySettings", "TeamBodies", "safety_layer_from_parameters"]


@dataclass(frozen=True)
class TeamBodies:
    """A team whose robots differ: each one's footprint (m, its diameter) and actuator limits by
    id, and the footprint ``min_distance`` is meant for (``reference``). Robots i and j keep their
    centres ``min_distance + (f_i + f_j) / 2 - reference`` apart: the same clearance
    ``min_distance - reference`` between their bodies whatever their sizes (two robots of the
    reference footprint: ``min_distance``). A robot sensed that is not in the table (an intruder)
    is taken as the largest and fastest of it."""

    ids: tuple[str, ...]
    footprints: tuple[float, ...]
    v_max: tuple[float, ...]
    omega_max: tuple[float, ...]
    reference: float

    def __post_init__(self) -> None:
        if not len(self.ids) == len(self.footprints) == len(self.v_max) == len(self.omega_max):
            raise ValueError(
                f"safety.robots: expected one footprint, v_max and omega_max per robot, got {len(self.ids)} robots, "
                f"{len(self.footprints)} footprints, {len(self.v_max)} v_max, {len(self.omega_max)} omega_max"
            )
        values = (*self.footprints, *self.v_max, *self.omega_max, self.reference)
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError("safety.robot_*: expected positive footprints and limits for every robot")

    @functools.cached_property
    def _table(self) -> tuple[dict[str, int], np.ndarray, np.ndarray, np.ndarray]:
        """Row by id, and the footprints and limits with a last row for a robot not in the table
        (the largest and fastest)."""
        index = {robot: k for k, robot in enumerate(self.ids)}
        columns = (self.footprints, self.v_max, self.omega_max)
        footprints, v_max, omega_max = (np.array([*values, max(values)]) for values in columns)
        return index, footprints, v_max, omega_max

    def neighbours(self, own: str, robots) -> dict[str, np.ndarray]:
        """The filter's per-neighbour arguments (``spacings``, ``v_max``, ``omega_max``) of
        ``robots`` as ``own`` senses them (:meth:`cmas_common.safety.SafetyFilter.filter`)."""
        index, footprints, v_max, omega_max = self._table
        last = len(self.ids)
        rows = np.array([index.get(robot, last) for robot in robots], dtype=int)
        spacings = (footprints[index.get(own, last)] + footprints[rows]) / 2 - self.reference
        return {"spacings": spacings, "v_max": v_max[rows], "omega_max": omega_max[rows]}


@dataclass(frozen=True)
class SafetySettings:
    """What a robot's filter needs besides its limits and period (lengths in m; the module
    docstring of :mod:`cmas_common.safety` defines each)."""

    min_distance: float
    body_radius: float
    look_ahead: float = 0.05
    look_aside: float = 0.05
    barrier_gain: float = 10.0
    localization_error: float = 0.0
    obstacles: tuple[tuple[float, float, float], ...] = ()
    arena: tuple[float, float, float, float] | None = None
    deadlock_breaker: bool = False
    neighbour_limits: ActuatorLimits | None = None
    bodies: TeamBodies | None = None  # a team of robots of different sizes or limits
    robot: str = ""  # this robot's id in ``bodies``


@dataclass
class SafetyActivity:
    """The filter's record: ``steps`` filtered, ``changed`` (the command differs from nominal),
    ``infeasible`` (no command met every barrier: the least violating one was sent),
    ``largest_change`` (|W (u - u_nom)|), ``largest_change_at`` (s), ``circulating`` steps."""

    steps: int = 0
    changed: int = 0
    infeasible: int = 0
    largest_change: float = 0.0
    largest_change_at: float = math.nan
    circulating: int = 0

    def as_dict(self) -> dict:
        return {
            "steps": self.steps,
            "changed": self.changed,
            "changed_fraction": self.changed / self.steps if self.steps else 0.0,
            "infeasible": self.infeasible,
            "largest_change": self.largest_change,
            "largest_change_at": None if math.isnan(self.largest_change_at) else self.largest_change_at,
            "circulating": self.circulating,
        }


class SafetyLayer:
    """One robot's safety filter over its last report of the robots around it."""

    def __init__(self, limits: ActuatorLimits, period: float, settings: SafetySettings):
        core = SafetyFilter(
            limits,
            settings.min_distance,
            look_ahead=settings.look_ahead,
            look_aside=settings.look_aside,
            barrier_gain=settings.barrier_gain,
            period=period,
            localization_error=settings.localization_error,
            body_radius=settings.body_radius,
            obstacles=settings.obstacles,
            arena=settings.arena,
            neighbour_limits=settings.neighbour_limits,
        )
        self.filter: SafetyFilter | DeadlockBreaker = DeadlockBreaker(core) if settings.deadlock_breaker else core
        self.bodies, self.robot = settings.bodies, settings.robot
        self.activity = SafetyActivity()
        self.report_stamp: float | None = None  # s, the stamp of the last report sensed
        self._positions = np.zeros((0, 2))
        self._headings = np.zeros(0)
        self._ages = np.zeros(0)
        self._ids: list[str] = []  # the robots of the last report, with bodies
        self._heard: dict[str, tuple[float, float, float, float]] = {}  # robot -> (stamp, x, y, heading)
        self._scanned: np.ndarray | None = None  # (C, 3) circles in the world frame

    def sense(self, stamp: float, x, y, heading, age, ids=()) -> None:
        """A report stamped ``stamp``: the robots sensed, each ``age`` s old at the stamp, by id
        (``ids``: needed with bodies)."""
        self.report_stamp = stamp
        self._ids = list(ids) if len(ids) else [""] * len(x)  # by no id: the team's largest
        self._positions = np.column_stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)])
        self._headings = np.asarray(heading, dtype=float)
        self._ages = np.asarray(age, dtype=float)

    def hear(self, robot: str, stamp: float, x: float, y: float, heading: float) -> None:
        """Another robot's state stamped ``stamp`` (its own pose); the last one per robot is kept."""
        if all(math.isfinite(value) for value in (stamp, x, y, heading)):
            self._heard[robot] = (stamp, x, y, heading)

    def scan(self, circles) -> None:
        """The circles (x, y, r) in the world that the robot's last range scan shows."""
        self._scanned = np.asarray(circles, dtype=float).reshape(-1, 3)

    def _sensed(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, headings and ages at ``t`` of every robot reported or heard."""
        since = 0.0 if self.report_stamp is None else max(0.0, t - self.report_stamp)
        positions, headings, ages = self._positions, self._headings, self._ages + since
        if self._heard:
            heard = np.array(list(self._heard.values()))
            positions = np.vstack([positions, heard[:, 1:3]])
            headings = np.concatenate([headings, heard[:, 3]])
            ages = np.concatenate([ages, np.maximum(0.0, t - heard[:, 0])])
        return positions, headings, ages

    def apply(self, t: float, pose, v: float, omega: float, distance: float | None = None) -> tuple[float, float]:
        """The safe command nearest (v, omega) at time ``t`` for the robot at ``pose``; with no
        report yet, the command within the limits only if nothing is known to be near (the filter
        with no robot: obstacles and arena still hold). ``distance`` (m): how far a follower is
        from its place (the deadlock breaker's progress measure)."""
        positions, headings, ages = self._sensed(t)
        scanned = self._scanned if self._scanned is not None and len(self._scanned) else None
        bodies: dict = {}
        if self.bodies is not None and len(positions):
            bodies = self.bodies.neighbours(self.robot, [*self._ids, *self._heard])
        if isinstance(self.filter, DeadlockBreaker):
            result = self.filter.filter(
                pose, v, omega, positions, headings, ages, error=distance, sensed=scanned, **bodies
            )
            self.activity.circulating = self.filter.steps
        else:
            result = self.filter.filter(pose, v, omega, positions, headings, ages, sensed=scanned, **bodies)
        record = self.activity
        record.steps += 1
        record.changed += int(result.changed)
        record.infeasible += int(result.infeasible)
        if result.change > record.largest_change:
            record.largest_change, record.largest_change_at = float(result.change), t
        return float(result.v), float(result.omega)


def safety_layer_from_parameters(
    p: Mapping[str, Any], limits: ActuatorLimits, control_rate: float, robot: str
) -> SafetyLayer | None:
    """The safety filter of an agent's ``safety.*`` parameters (``p``: every parameter of
    :data:`cmas_common.agent_parameters.SAFETY` by its dotted name), None while
    ``safety.min_distance`` is 0; ``limits``: the agent's own, ``robot``: its id."""
    if p["safety.min_distance"] == 0:
        return None
    obstacles = list(p["safety.obstacles"] or [])
    if len(obstacles) % 3:
        raise ValueError(f"safety.obstacles: expected [x, y, r] concatenated, got {len(obstacles)} numbers")
    arena = p["safety.arena"]
    if arena is not None and len(arena) != 4:
        raise ValueError(f"safety.arena: expected [x_min, x_max, y_min, y_max], got {list(arena)}")
    neighbours = ActuatorLimits.from_parameters(
        p["safety.neighbour_v_max"] or (limits.v_max or 0.0),
        p["safety.neighbour_omega_max"] or (limits.omega_max or 0.0),
    )
    settings = SafetySettings(
        min_distance=p["safety.min_distance"],
        body_radius=p["safety.body_radius"] or p["safety.min_distance"] / 2,
        look_ahead=p["safety.look_ahead"],
        look_aside=p["safety.look_aside"],
        barrier_gain=p["safety.barrier_gain"],
        localization_error=p["safety.localization_error"],
        obstacles=tuple(tuple(obstacles[k : k + 3]) for k in range(0, len(obstacles), 3)),
        arena=None if arena is None else (arena[0], arena[1], arena[2], arena[3]),
        deadlock_breaker=p["safety.deadlock_breaker"],
        neighbour_limits=neighbours,
        bodies=_team_bodies(p),
        robot=robot,
    )
    return SafetyLayer(limits, 1.0 / control_rate, settings)


def _team_bodies(p: Mapping[str, Any]) -> TeamBodies | None:
    """The team's footprints and limits by id (``safety.robots``), None for a team all alike."""
    robots = [r for r in p["safety.robots"] or [] if r]
    if not robots:
        return None
    return TeamBodies(
        tuple(robots),
        tuple(p["safety.robot_footprints"] or []),
        tuple(p["safety.robot_v_max"] or []),
        tuple(p["safety.robot_omega_max"] or []),
        p["safety.reference_footprint"],
    )
