"""Reference trajectories for the leader (ROS-free).

Every trajectory is a smooth plane curve r(t) = (x_r(t), y_r(t)) with analytic first and second
time derivatives. From them the reference heading and velocities follow as

    phi_r   = atan2(y_r', x_r')                       (made continuous over laps: unwrapped)
    v_r     = sqrt(x_r'^2 + y_r'^2)                  (>= 0 by construction)
    omega_r = (x_r' y_r'' - y_r' x_r'') / v_r^2

which is the corrected form of the paper's eq. (7) (errata 1: atan(y'^2/x'^2) is wrong).

``phi_r`` must be continuous even when a single instant is sampled, so that a controller node
asking for ``sample(t)`` at any t gets the same branch as ``sample_many`` would. Each trajectory
therefore tabulates its unwrapped heading once, densely over one period (or over an open path's
duration); ``atan2`` gives the exact value, the table only picks its 2*pi branch.

Build one from a scenario dictionary with :func:`reference_from_config`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from cmas_common.angles import wrap_angle
from cmas_common.fields import Fields
from cmas_leader.tracking import ReferenceSample

__all__ = [
    "Circle",
    "Lemniscate",
    "ReferenceSeries",
    "Trajectory",
    "WaypointPath",
    "reference_from_config",
]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ReferenceSeries:
    """The reference sampled at times ``t``: arrays of equal length, ``phi`` unwrapped."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    v: np.ndarray
    omega: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    @property
    def poses(self) -> np.ndarray:
        """Reference poses, shape (n, 3): columns x, y, phi."""
        return np.column_stack([self.x, self.y, self.phi])

    def sample(self, k: int) -> ReferenceSample:
        """The k-th sample as a :class:`ReferenceSample`."""
        return ReferenceSample(
            float(self.x[k]), float(self.y[k]), float(self.phi[k]), float(self.v[k]), float(self.omega[k])
        )


class Trajectory(ABC):
    """A reference curve with analytic derivatives; subclasses implement :meth:`derivatives`.

    ``period`` is the lap time of a closed curve (the reference repeats with that period), or
    ``None`` for an open path, which is at rest at its start before t = 0 and at its end after
    ``duration``.
    """

    period: float | None = None
    duration: float = math.inf

    _HEADING_TABLE_POINTS = 4096

    @abstractmethod
    def derivatives(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at times ``ts``: three arrays of shape (n, 2)."""

    # -- public sampling ---------------------------------------------------------------------

    def sample(self, t: float) -> ReferenceSample:
        """The reference at time ``t`` (seconds)."""
        return self.sample_many(np.array([float(t)])).sample(0)

    def sample_many(self, ts: np.ndarray) -> ReferenceSeries:
        """The reference at every time in ``ts`` (1-D), vectorised."""
        ts = np.asarray(ts, dtype=float).reshape(-1)
        if not np.all(np.isfinite(ts)):
            raise ValueError("t: expected finite times")
        pos, vel, acc = self.derivatives(ts)
        speed_sq = vel[:, 0] ** 2 + vel[:, 1] ** 2
        speed = np.sqrt(speed_sq)
        moving = speed > 1e-12
        branch = self._heading_guess(ts)
        exact = np.arctan2(vel[:, 1], vel[:, 0])
        phi = np.where(moving, branch + wrap_angle(exact - branch), branch)
        cross = vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]
        omega = np.divide(cross, speed_sq, out=np.zeros_like(cross), where=moving)
        return ReferenceSeries(ts, pos[:, 0].copy(), pos[:, 1].copy(), phi, speed, omega)

    # -- heading branch ----------------------------------------------------------------------

    def _heading_guess(self, ts: np.ndarray) -> np.ndarray:
        """A continuous heading within pi of the true one: the tabulated unwrapped heading."""
        if not hasattr(self, "_table_t"):
            self._build_heading_table()
        if self.period is not None:
            laps = np.floor(ts / self.period)
            local = ts - laps * self.period
            return np.interp(local, self._table_t, self._table_phi) + laps * self._turn_per_lap
        return np.interp(np.clip(ts, 0.0, self.duration), self._table_t, self._table_phi)

    def _build_heading_table(self) -> None:
        span = self.period if self.period is not None else self.duration
        n = self._HEADING_TABLE_POINTS
        while True:
            grid = np.linspace(0.0, span, n + 1)
            _, vel, _ = self.derivatives(grid)
            phi = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0]))
            if np.max(np.abs(np.diff(phi))) < 0.25 or n >= 2**20:
                break
            n *= 4
        self._table_t = grid
        self._table_phi = phi
        if self.period is not None:
            laps = round((phi[-1] - phi[0]) / _TWO_PI)
            self._turn_per_lap = laps * _TWO_PI


class Circle(Trajectory):
    """A circle travelled at constant speed.

    Parameters
    ----------
    center : (x, y) of the centre, m.
    radius : m, > 0. The paper's circle is 4 m in diameter: radius 2.
    speed : reference speed v_r, m/s, > 0.
    direction : +1 counter-clockwise, -1 clockwise.
    start_phase : polar angle of the start point about the centre, rad (0: start at
        centre + (radius, 0)).

    ``omega_r = direction * speed / radius``; with the defaults the reference starts at (2, 0)
    heading pi/2, the paper scenario as we read it.
    """

    def __init__(
        self, center=(0.0, 0.0), radius: float = 2.0, speed: float = 0.2, direction: int = 1, start_phase: float = 0.0
    ):
        args = Fields.arguments(radius=radius, speed=speed, start_phase=start_phase)
        self.center = _point("center", center)
        self.radius = args.number("radius", positive=True)
        self.speed = args.number("speed", positive=True)
        self.direction = _direction("direction", direction)
        self.start_phase = args.number("start_phase")
        self.period = _TWO_PI * self.radius / self.speed

    def derivatives(self, ts):
        rate = self.direction * self.speed / self.radius
        theta = self.start_phase + rate * ts
        c, s = np.cos(theta), np.sin(theta)
        r = self.radius
        pos = np.column_stack([self.center[0] + r * c, self.center[1] + r * s])
        vel = np.column_stack([-r * rate * s, r * rate * c])
        acc = np.column_stack([-r * rate**2 * c, -r * rate**2 * s])
        return pos, vel, acc

    def __repr__(self) -> str:
        return (
            f"Circle(center={self.center}, radius={self.radius}, speed={self.speed}, "
            f"direction={self.direction}, start_phase={self.start_phase})"
        )


class Lemniscate(Trajectory):
    """A figure-eight: the lemniscate of Gerono, travelled with a uniform parameter rate.

        x = cx + (width/2) sin(theta),  y = cy + (height/2) sin(2 theta),
        theta = start_phase + direction * 2 pi t / period.

    The speed varies along the curve but never vanishes (x' = 0 only where |y'| is largest).
    With start_phase 0 the reference starts at the crossing point, the centre.

    Parameters
    ----------
    center : (x, y), m.
    width, height : extent of the figure along x and y, m, > 0.
    period : time of one full figure-eight, s, > 0.
    direction : +1 or -1 (the sense in which the figure is travelled).
    start_phase : rad.
    """

    def __init__(
        self,
        center=(0.0, 0.0),
        width: float = 4.0,
        height: float = 2.0,
        period: float = 60.0,
        direction: int = 1,
        start_phase: float = 0.0,
    ):
        args = Fields.arguments(width=width, height=height, period=period, start_phase=start_phase)
        self.center = _point("center", center)
        self.width = args.number("width", positive=True)
        self.height = args.number("height", positive=True)
        self.lap_time = args.number("period", positive=True)
        self.period = self.lap_time
        self.direction = _direction("direction", direction)
        self.start_phase = args.number("start_phase")

    def derivatives(self, ts):
        rate = self.direction * _TWO_PI / self.lap_time
        theta = self.start_phase + rate * ts
        a, b = 0.5 * self.width, 0.5 * self.height
        s1, c1 = np.sin(theta), np.cos(theta)
        s2, c2 = np.sin(2 * theta), np.cos(2 * theta)
        pos = np.column_stack([self.center[0] + a * s1, self.center[1] + b * s2])
        vel = np.column_stack([a * rate * c1, 2 * b * rate * c2])
        acc = np.column_stack([-a * rate**2 * s1, -4 * b * rate**2 * s2])
        return pos, vel, acc

    def __repr__(self) -> str:
        return (
            f"Lemniscate(center={self.center}, width={self.width}, "
            f"height={self.height}, period={self.period}, direction={self.direction}, "
            f"start_phase={self.start_phase})"
        )


class WaypointPath(Trajectory):
    """A C2 cubic spline through waypoints, travelled at (nearly) constant speed.

    The spline is parameterised by cumulative chord length u (periodic end conditions when
    ``closed``, natural ones otherwise). Its arc length s(u) is tabulated densely and the time
    law u(t) is a cubic spline through (s(u)/speed, u), so position, velocity and acceleration
    all come from the two splines by the chain rule and stay mutually consistent; the speed is
    constant to the accuracy of that table (about 1e-6 relative for smooth paths).

    A closed path repeats with ``period`` = length/speed. An open path starts at the first
    waypoint at t = 0, ends at the last at ``duration``, and is at rest there (v_r = 0,
    omega_r = 0, heading held) before and after.

    Parameters
    ----------
    waypoints : (n, 2) points, m; consecutive points distinct. Closed paths need n >= 3 distinct
        points (the first point is not repeated at the end; if it is, it is dropped).
    speed : m/s, > 0.
    closed : whether the path returns to the first waypoint.
    """

    _ARC_POINTS_PER_SEGMENT = 200

    def __init__(self, waypoints, speed: float = 0.2, closed: bool = True):
        args = Fields.arguments(speed=speed, closed=closed)
        points = _waypoints("waypoints", waypoints)
        self.speed = args.number("speed", positive=True)
        self.closed = args.boolean("closed")
        if closed and np.allclose(points[0], points[-1]):
            points = points[:-1]
        if closed and len(points) < 3:
            raise ValueError(f"waypoints: a closed path needs at least 3 distinct points, got {len(points)}")
        self.waypoints = points
        from scipy.interpolate import CubicSpline  # noqa: PLC0415 (slow to import; only waypoint paths need it)

        knots_xy = np.vstack([points, points[:1]]) if closed else points
        chords = np.hypot(*np.diff(knots_xy, axis=0).T)
        u_knots = np.concatenate([[0.0], np.cumsum(chords)])
        self._path = CubicSpline(u_knots, knots_xy, bc_type="periodic" if closed else "natural")
        self._u_total = u_knots[-1]

        n = self._ARC_POINTS_PER_SEGMENT * (len(u_knots) - 1)
        u = np.linspace(0.0, self._u_total, n + 1)
        tangent_norm = np.hypot(*self._path(u, 1).T)
        if np.min(tangent_norm) < 1e-9 * self._u_total:
            raise ValueError(
                "waypoints: the spline through these points has a cusp (zero tangent); move or remove a waypoint"
            )
        arc = np.concatenate([[0.0], np.cumsum(0.5 * (tangent_norm[1:] + tangent_norm[:-1]) * np.diff(u))])
        self.length = float(arc[-1])
        t_grid = arc / self.speed
        if closed:
            self.period = float(t_grid[-1])
            self._drift = self._u_total / self.period
            # u(t) - drift * t is periodic; both splines extrapolate periodically
            self._time_law = CubicSpline(t_grid, u - self._drift * t_grid, bc_type="periodic")
        else:
            self.period = None
            self.duration = float(t_grid[-1])
            self._drift = 0.0
            self._time_law = CubicSpline(t_grid, u)

    def derivatives(self, ts):
        if self.closed:
            u = self._time_law(ts) + self._drift * ts
            du = self._time_law(ts, 1) + self._drift
            ddu = self._time_law(ts, 2)
        else:
            local = np.clip(ts, 0.0, self.duration)
            moving = (ts >= 0.0) & (ts <= self.duration)
            u = np.clip(self._time_law(local), 0.0, self._u_total)
            du = np.where(moving, self._time_law(local, 1), 0.0)
            ddu = np.where(moving, self._time_law(local, 2), 0.0)
        d1 = self._path(u, 1)
        pos = self._path(u)
        vel = d1 * du[:, None]
        acc = self._path(u, 2) * (du**2)[:, None] + d1 * ddu[:, None]
        return pos, vel, acc

    def __repr__(self) -> str:
        return (
            f"WaypointPath({len(self.waypoints)} waypoints, speed={self.speed}, "
            f"closed={self.closed}, length={self.length:.3f})"
        )


# -- configuration ---------------------------------------------------------------------------

_TYPES: dict[str, type[Trajectory]] = {
    "circle": Circle,
    "lemniscate": Lemniscate,
    "waypoints": WaypointPath,
}
_KEYS = {
    "circle": ("center", "radius", "speed", "direction", "start_phase"),
    "lemniscate": ("center", "width", "height", "period", "direction", "start_phase"),
    "waypoints": ("waypoints", "speed", "closed"),
}
_REQUIRED = {"waypoints": ("waypoints",)}


def reference_from_config(config: Mapping[str, Any], where: str = "reference") -> Trajectory:
    """Build a trajectory from a scenario dictionary, e.g.

    ``{'type': 'circle', 'center': [0, 0], 'radius': 2.0, 'speed': 0.2, 'direction': 1,
    'start_phase': 0.0}``; ``{'type': 'lemniscate', 'width': 4, 'height': 2, 'period': 60}``;
    ``{'type': 'waypoints', 'waypoints': [[0, 0], [2, 0], [2, 2]], 'speed': 0.2,
    'closed': True}``.

    Keys other than ``type`` are optional except ``waypoints``; omitted ones take the
    constructor defaults. Unknown keys and bad values raise ``ValueError`` naming the field as
    ``<where>.<key>``.
    """
    fields = Fields("", where, config)
    kind = fields.text("type", None, choices=tuple(_TYPES))
    fields.expect_keys(("type",) + _KEYS[kind], required=_REQUIRED.get(kind, ()))
    try:
        return _TYPES[kind](**{k: v for k, v in config.items() if k != "type"})
    except ValueError as error:
        raise ValueError(f"{where}.{error}") from None


# -- validation helpers (messages start with the field name) ---------------------------------


def _direction(name: str, value: Any) -> int:
    if isinstance(value, bool) or value not in (1, -1):
        raise ValueError(f"{name}: expected +1 (counter-clockwise) or -1 (clockwise), got {value!r}")
    return int(value)


def _point(name: str, value: Any) -> tuple[float, float]:
    try:
        point = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        point = None
    if (
        point is None
        or point.shape != (2,)
        or not np.all(np.isfinite(point))
        or any(isinstance(c, bool) for c in np.ravel(np.asarray(value, dtype=object)))
    ):
        raise ValueError(f"{name}: expected a point [x, y] of two finite numbers, got {value!r}")
    return float(point[0]), float(point[1])


def _waypoints(name: str, value: Any) -> np.ndarray:
    try:
        points = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        points = None
    if points is None or points.ndim != 2 or points.shape[1] != 2 or len(points) < 2 or not np.all(np.isfinite(points)):
        raise ValueError(f"{name}: expected a list of at least 2 points [x, y] of finite numbers, got {value!r}")
    steps = np.hypot(*np.diff(points, axis=0).T)
    if np.any(steps == 0):
        k = int(np.argmax(steps == 0))
        raise ValueError(f"{name}: points {k} and {k + 1} coincide")
    return points


def reference_from_parameters(values: Mapping[str, Any], where: str = "reference") -> Trajectory:
    """The trajectory of a node's ``reference.*`` ROS parameters ({name: value}): as
    :func:`reference_from_config`, with ROS's flat arrays ([x0, y0, x1, y1, ...] waypoints) folded."""
    config = {k: (list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v) for k, v in values.items()}
    flat = config.get("waypoints")
    if flat and not isinstance(flat[0], (list, tuple)):
        config["waypoints"] = [flat[k : k + 2] for k in range(0, len(flat), 2)]
    return reference_from_config(config, where)
