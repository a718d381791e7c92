"""A formation protocol for unicycle followers (ROS-free).

Each follower has a *place*: an offset a = (a_x, a_y) in the leader's frame (a_x forward, a_y to
the leader's left). With the leader at pose (x_0, y_0, phi_0) moving at (v_0, omega_0), the place
is at p* = (x_0, y_0) + R(phi_0) a and moves with velocity R(phi_0) (v_0 - omega_0 a_y,
omega_0 a_x), so its own path has

    v*     = sqrt((v_0 - omega_0 a_y)^2 + (omega_0 a_x)^2)
    phi*   = phi_0 + atan2(omega_0 a_x, v_0 - omega_0 a_y)
    omega* = omega_0                        (for constant v_0, omega_0)

On a circle of radius v_0 / omega_0 a place at distance r from the centre moves at
|omega_0| r. The follower tracks the place's virtual trajectory (p*, phi*, v*, omega*) with
Kanayama's law (:class:`FormationTracker`), computed from the observer's leader estimate only
(:mod:`cmas_follower.leader_observer`), and saturates to its limits; the safety filter
(:mod:`cmas_common.safety`) comes after. At e = 0 the law commands exactly (v*, omega*), and the
unicycle under a held (v*, omega*) stays on the place's arc, so a correct estimate leaves no
steady error, 50 Hz hold included.

Shapes: :func:`line`, :func:`wedge`, :func:`circle` (``spacing`` m between neighbouring places,
none at the leader's own position); :func:`check_formation` refuses a shape whose places the
limits cannot hold; :func:`assign_places` gives the places to the followers by proximity at the
start (the least sum of squared distances).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.fields import Fields

__all__ = [
    "SHAPES",
    "FormationCommand",
    "FormationError",
    "FormationTracker",
    "assign_places",
    "check_formation",
    "circle",
    "line",
    "place_reference",
    "place_speed",
    "shape",
    "wedge",
]

AgentId = Hashable


class FormationError(ValueError):
    """A formation the limits cannot hold, or a shape that cannot be built."""


# -- shapes ---------------------------------------------------------------------------------------


def _count_and_spacing(n, spacing) -> tuple[int, float]:
    args = Fields.arguments(error=FormationError, n=n, spacing=spacing)
    return args.integer("n", minimum=1), args.number("spacing", positive=True, unit="m")


def line(n: int, spacing: float, *, abreast: bool = True) -> np.ndarray:
    """(n, 2) places in a line through the leader: abreast (sideways, alternately left and right:
    +s, -s, +2s, -2s, ...) or, if not ``abreast``, in a column behind it (-s, -2s, ...)."""
    n, spacing = _count_and_spacing(n, spacing)
    k = np.arange(1, n + 1)
    if not abreast:
        return np.column_stack([-spacing * k, np.zeros(n)])
    side = np.where(k % 2 == 1, 1.0, -1.0)
    return np.column_stack([np.zeros(n), side * spacing * ((k + 1) // 2)])


def wedge(n: int, spacing: float, *, angle: float = math.pi / 4) -> np.ndarray:
    """(n, 2) places on the two arms of a V behind the leader, ``angle`` rad off its backward
    axis, alternately left and right, ``spacing`` m apart along each arm."""
    n, spacing = _count_and_spacing(n, spacing)
    angle = Fields.arguments(error=FormationError, angle=angle).number(
        "angle", positive=True, maximum=math.pi / 2, unit="rad"
    )
    k = np.arange(1, n + 1)
    side = np.where(k % 2 == 1, 1.0, -1.0)
    along = spacing * ((k + 1) // 2)
    return np.column_stack([-along * math.cos(angle), side * along * math.sin(angle)])


def circle(n: int, spacing: float) -> np.ndarray:
    """(n, 2) places on a circle round the leader, neighbouring places ``spacing`` m apart and
    the circle's radius at least ``spacing``; the first place straight behind the leader."""
    n, spacing = _count_and_spacing(n, spacing)
    radius = spacing if n < 6 else spacing / (2.0 * math.sin(math.pi / n))
    angles = math.pi + 2.0 * math.pi * np.arange(n) / n
    return np.column_stack([radius * np.cos(angles), radius * np.sin(angles)])


#: The shapes :func:`shape` builds by name.
SHAPES = {"line": line, "wedge": wedge, "circle": circle}


def shape(name: str, n: int, spacing: float, **options) -> np.ndarray:
    """The (n, 2) places of the shape ``name`` (a key of :data:`SHAPES`)."""
    if name not in SHAPES:
        raise FormationError(f"shape: expected one of {', '.join(SHAPES)}, got {name!r}")
    return SHAPES[name](n, spacing, **options)


# -- the place's trajectory -----------------------------------------------------------------------


def place_speed(offset: Sequence[float], v: float, omega: float) -> float:
    """m/s, the speed of the place ``offset`` of a leader moving at (v, omega)."""
    a_x, a_y = offset
    return math.hypot(v - omega * a_y, omega * a_x)


def place_reference(leader, offset: Sequence[float]) -> tuple[float, float, float, float, float]:
    """(x*, y*, phi*, v*, omega*) of the place ``offset`` of a leader state (x, y, heading, v,
    omega) (a :class:`~cmas_follower.leader_observer.LeaderEstimate` or a 5-sequence). A place at
    rest (v* below 1e-9) takes the leader's heading."""
    if hasattr(leader, "heading"):
        x, y, phi, v, omega = leader.x, leader.y, leader.heading, leader.v, leader.omega
    else:
        x, y, phi, v, omega = leader
    a_x, a_y = offset
    c, s = math.cos(phi), math.sin(phi)
    forward, sideways = v - omega * a_y, omega * a_x
    speed = math.hypot(forward, sideways)
    heading = phi + math.atan2(sideways, forward) if speed > 1e-9 else phi
    return x + c * a_x - s * a_y, y + s * a_x + c * a_y, heading, speed, omega


# -- feasibility ----------------------------------------------------------------------------------


def _range(name: str, value) -> tuple[float, float]:
    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            raise FormationError(f"{name}: expected a number or (low, high), got {value!r}")
        args = Fields.arguments(error=FormationError, **{f"{name}[0]": value[0], f"{name}[1]": value[1]})
        low, high = args.number(f"{name}[0]"), args.number(f"{name}[1]")
        if low > high:
            raise FormationError(f"{name}: expected low <= high, got {value!r}")
        return low, high
    number = Fields.arguments(error=FormationError, **{name: value}).number(name)
    return number, number


def check_formation(
    offsets: Mapping[AgentId, Sequence[float]],
    v_r,
    omega_r,
    limits: ActuatorLimits,
    fraction: float = 0.9,
) -> None:
    """Refuse (FormationError) a formation whose places need more than ``fraction`` of the limits.

    ``v_r``, ``omega_r``: the reference's speed and turn rate, numbers or (low, high) ranges. A
    place's speed is convex in (v_r, omega_r), so its largest is at a corner of the ranges; each
    place needs it <= fraction v_max, and |omega_r| <= fraction omega_max (every place turns at
    omega_r). The message names the follower, its place, the speed and where it is reached.
    """
    fraction = Fields.arguments(error=FormationError, fraction=fraction).number("fraction", positive=True, maximum=1.0)
    v_range, w_range = _range("v_r", v_r), _range("omega_r", omega_r)
    corners = [(v, w) for v in v_range for w in w_range]
    if limits.omega_max is not None:
        worst = max(abs(w) for w in w_range)
        if worst > fraction * limits.omega_max:
            raise FormationError(
                f"omega_r: the reference turns at up to {worst:g} rad/s, more than {fraction:g} omega_max = "
                f"{fraction * limits.omega_max:g} rad/s"
            )
    if limits.v_max is None:
        return
    allowed = fraction * limits.v_max
    for agent, offset in offsets.items():
        a_x, a_y = (float(c) for c in offset)
        speed, (v, w) = max((place_speed((a_x, a_y), v, w), (v, w)) for v, w in corners)
        if speed > allowed:
            where = f" ({speed / abs(w):.3g} m from the circle's centre)" if w != 0 else ""
            raise FormationError(
                f"{agent}: its place ({a_x:g}, {a_y:g}) m in the leader's frame moves at {speed:.3g} m/s at "
                f"v_r = {v:g} m/s, omega_r = {w:g} rad/s{where}, more than {fraction:g} v_max = {allowed:.3g} m/s"
            )


# -- assignment -----------------------------------------------------------------------------------


def assign_places(positions, leader_pose: Sequence[float], offsets) -> np.ndarray:
    """(N,) the place (row of ``offsets``, (N, 2) in the leader's frame) of each follower at
    ``positions`` (N, 2) about a leader at ``leader_pose`` = (x, y, phi): the assignment of least
    sum of squared distances (exact, :func:`min_cost_assignment`).

    With straight paths to its places at the same pace, such an assignment keeps the followers
    apart once they start far enough apart (Turpin, Michael and Kumar, CAPT, IJRR 2014), so a
    crossed start becomes a short move each. Deterministic: every follower that knows every
    follower's position at the same instant computes the same assignment (docs/formation.md).
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    offsets = np.asarray(offsets, dtype=float).reshape(-1, 2)
    if len(positions) != len(offsets):
        raise FormationError(f"assign_places: {len(positions)} followers for {len(offsets)} places")
    x, y, phi = (float(c) for c in leader_pose)
    c, s = math.cos(phi), math.sin(phi)
    places = np.column_stack([x + c * offsets[:, 0] - s * offsets[:, 1], y + s * offsets[:, 0] + c * offsets[:, 1]])
    cost = ((positions[:, None, :] - places[None, :, :]) ** 2).sum(axis=2)
    return min_cost_assignment(cost)


def min_cost_assignment(cost) -> np.ndarray:
    """(n,) the column of each row of the square ``cost`` matrix in an assignment of least total
    cost: the Hungarian method with potentials (O(n^3), exact; ties to the lower index)."""
    cost = np.asarray(cost, dtype=float)
    n = len(cost)
    if cost.shape != (n, n) or not np.isfinite(cost).all():
        raise FormationError(f"min_cost_assignment: expected a finite square matrix, got shape {cost.shape}")
    u, v = np.zeros(n + 1), np.zeros(n + 1)
    owner = np.zeros(n + 1, dtype=int)  # owner[j]: the row (1-based) holding column j; column 0 is a sentinel
    for row in range(1, n + 1):
        owner[0], col = row, 0
        slack = np.full(n + 1, np.inf)
        came_from = np.zeros(n + 1, dtype=int)
        used = np.zeros(n + 1, dtype=bool)
        while True:
            used[col] = True
            i = owner[col]
            reduced = cost[i - 1] - u[i] - v[1:]
            free = ~used[1:]
            better = free & (reduced < slack[1:])
            slack[1:][better] = reduced[better]
            came_from[1:][better] = col
            candidates = np.where(free, slack[1:], np.inf)
            nxt = int(np.argmin(candidates)) + 1
            delta = candidates[nxt - 1]
            u[owner[used]] += delta
            v[used] -= delta
            slack[1:][free] -= delta
            col = nxt
            if owner[col] == 0:
                break
        while col:
            prev = came_from[col]
            owner[col] = owner[prev]
            col = prev
    out = np.zeros(n, dtype=int)
    out[owner[1:] - 1] = np.arange(n)
    return out


# -- the tracking law -----------------------------------------------------------------------------


@dataclass(frozen=True)
class FormationCommand:
    """One step's command (within the limits) and the error against the place: ``e_x``, ``e_y``
    (m, the follower's frame), ``e_heading`` (rad, phi* - phi wrapped), ``distance`` (m);
    ``place``: (x*, y*, phi*, v*, omega*)."""

    v: float
    omega: float
    e_x: float
    e_y: float
    e_heading: float
    distance: float
    place: tuple[float, float, float, float, float]


class FormationTracker:
    """A follower's drive to its place: Kanayama's law on the place's virtual trajectory.

    v = v* cos e_theta + k_x e_x,  omega = omega* + v* (k_y e_y + k_theta sin e_theta),
    saturated to ``limits``.

    Parameters
    ----------
    offset : (a_x, a_y) m, the place in the leader's frame.
    limits : the follower's actuator limits.
    kx : 1/s; ky : 1/m^2; ktheta : 1/m (all > 0).
    """

    def __init__(
        self,
        offset: Sequence[float],
        limits: ActuatorLimits,
        kx: float = 1.0,
        ky: float = 25.0,
        ktheta: float = 10.0,
    ):
        try:
            a_x, a_y = offset
        except (TypeError, ValueError):
            raise FormationError(f"offset: expected (a_x, a_y), got {offset!r}") from None
        args = Fields.arguments(error=FormationError, **{"offset[0]": a_x, "offset[1]": a_y})
        self.offset = (args.number("offset[0]", unit="m"), args.number("offset[1]", unit="m"))
        gains = Fields.arguments(error=FormationError, kx=kx, ky=ky, ktheta=ktheta)
        self.kx, self.ky, self.ktheta = (gains.number(k, positive=True) for k in ("kx", "ky", "ktheta"))
        if not isinstance(limits, ActuatorLimits):
            raise FormationError(f"limits: expected ActuatorLimits, got {limits!r}")
        self.limits = limits

    def command(self, pose: Sequence[float], leader) -> FormationCommand:
        """The command for a follower at ``pose`` = (x, y, phi) from a leader estimate."""
        place = place_reference(leader, self.offset)
        x_r, y_r, phi_r, v_r, omega_r = place
        x, y, phi = (float(c) for c in pose)
        c, s = math.cos(phi), math.sin(phi)
        dx, dy = x_r - x, y_r - y
        e_x, e_y = c * dx + s * dy, -s * dx + c * dy
        e_heading = math.remainder(phi_r - phi, 2.0 * math.pi)
        v = v_r * math.cos(e_heading) + self.kx * e_x
        omega = omega_r + v_r * (self.ky * e_y + self.ktheta * math.sin(e_heading))
        v, omega = self.limits.saturate(v, omega)
        return FormationCommand(v, omega, e_x, e_y, e_heading, math.hypot(dx, dy), place)

    def __repr__(self) -> str:
        return f"FormationTracker(offset={self.offset}, kx={self.kx}, ky={self.ky}, ktheta={self.ktheta})"
