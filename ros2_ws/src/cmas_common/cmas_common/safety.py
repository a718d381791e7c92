"""A decentralized control-barrier-function safety filter for a unicycle (ROS-free).

The last thing before a command is sent, in the leader and in every follower. After Wang, Ames
and Egerstedt, "Safety barrier certificates for collisions-free multirobot systems" (IEEE T-RO
2017), through the near-identity diffeomorphism of the unicycle: the point

    p = (x, y) + R(phi) (l, -d)        (l ahead of the wheel axle, d to its right)

moves as p' = J(phi) u, J = [[cos phi, d cos phi - l sin phi], [sin phi, l cos phi + d sin phi]],
u = (v, omega), so every barrier on p is linear in both inputs (the robot may brake *or* swerve).
The centre is within rho = sqrt(l^2 + d^2) of p, so two points R + 2 rho apart keep the centres R
apart. The small offset d (``look_aside``) breaks the symmetry of a head-on meeting, where a
point on the axis gives the barrier no grip on omega and both robots only brake (a deadlock):
off the axis, both swerve to their right.

Constraints, each h >= 0 kept by h' >= -gamma h (gamma = ``barrier_gain``, 1/s):

- robot j (its look-ahead point q_j from its sensed pose): h = |p - q_j|^2 - R_j^2, the pair's
  condition split between the two (``responsibility`` 1/2 each): -2 (p - q_j)^T J u <= gamma h / 2;
- static circle (centre o, radius r_o): h = |p - o|^2 - R_o^2, this robot's alone;
- arena (rectangle): h = x_max' - p_x etc., linear;
- the actuator limits: -v_max <= v <= v_max (0 <= v without reverse), |omega| <= omega_max, as
  rows of the same problem, so nothing after the filter can undo its guarantee.

Robust margins (all lengths in m). With s_k = sqrt(v_max_k^2 + (rho omega_max_k)^2) the top speed
of robot k's look-ahead point, e_k its localization error, a_j the age of robot j's information
and T the control period (zero-order hold):

    R_j = d_min + 2 rho + e_i + e_j + s_j a_j + (s_i + s_j) T + (omega_max_i s_i + omega_max_j s_j) T^2 / 2
    R_o = r_o + r_body + rho + e_i + s_i T + omega_max_i s_i T^2 / 2

(d_min = ``min_distance``, centre to centre; r_body = ``body_radius``). s_j a_j covers how far
robot j may have moved since it was sensed, (s_i + s_j) T what both travel during one held
period, the T^2 term the bend of the look-ahead point's arc over a period. A neighbour whose
heading is unknown (NaN, a range sensor) is taken at its centre, with rho + v_max_j a_j in place of
s_j a_j. So whenever every inflated barrier is >= 0 at a decision, the true centres stay at least
d_min apart until the next one. Reverse is allowed by default: backing off is how a robot gets
out of a barrier its margin grew into.

The QP min |W (u - u_nom)|^2 over u subject to A u <= b is solved exactly: in z = W u it is the
projection of z_nom onto a convex polygon, whose optimum is z_nom, the projection onto one
violated edge, or the meeting point of two edges, so the closest feasible candidate among them is
the optimum (:func:`cmas_common.planar_qp.closest_point`). u = 0 satisfies every row while every
h >= 0, so the problem is infeasible only when some inflated barrier is already negative (a
neighbour closing faster than its margin, a stale message); then the filter minimizes the largest
violation of the safety rows within the actuator box (exactly, over the vertices of the plane's
arrangement: :func:`cmas_common.planar_qp.least_violation`), takes the command closest to nominal
among those, and flags it.

All robots of a team must use the same ``look_ahead``, ``look_aside`` and ``barrier_gain``: the split of a pair's
condition assumes both take half of the same barrier. docs/formation.md states what is proved.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.fields import Fields
from cmas_common.planar_qp import TOL as _TOL
from cmas_common.planar_qp import closest_point, least_violation

__all__ = ["DeadlockBreaker", "SafetyFilter", "SafetyResult", "circulation"]

_BOX_NAMES = ("v_max", "v_min", "omega_max", "omega_min")
_ARENA_NAMES = ("arena x_max", "arena x_min", "arena y_max", "arena y_min")
_QUARTER = np.array([0.0, math.pi / 2])  # cos(h - (0, pi/2)) = (cos h, sin h)
_NO_ROWS, _NO_BOUNDS, _NO_INDEX = np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=int)


@dataclass(frozen=True)
class SafetyResult:
    """What the filter sends and what it did.

    ``v``, ``omega``: the command; ``changed``: whether it differs from the nominal one; ``dv``,
    ``domega``: command minus nominal; ``change``: |W (u - u_nom)|; ``active``: the constraints
    tight at the command (``v_max``, ``omega_min``, ``robot 3``, ``obstacle 0``, ``arena x_max``);
    ``infeasible``: no command met every constraint (the least-violating one was sent);
    ``slack``: the largest violation left (0 when feasible); ``constraints``: rows considered
    (those that could bind within the actuator box).
    """

    v: float
    omega: float
    changed: bool
    dv: float
    domega: float
    change: float
    active: tuple[str, ...]
    infeasible: bool
    slack: float
    constraints: int


class SafetyFilter:
    """One robot's safety filter.

    Parameters
    ----------
    limits : the robot's actuator limits, both finite.
    min_distance : m, centre to centre between any two robots (> 0).
    look_ahead : m, l of the diffeomorphism (> 0).
    look_aside : m, d, the point's offset to the robot's right (>= 0; 0 is Wang et al.'s point).
    barrier_gain : 1/s, gamma, in (0, 1 / period] (the sampled condition needs gamma T <= 1).
    period : s, the control period T (commands held in between).
    localization_error : m, e_i, how far this robot's own pose estimate may be off.
    body_radius : m, the robot's radius against obstacles and the arena (default min_distance / 2).
    obstacles : (x, y, radius) circles the robot's centre must keep body_radius away from.
    arena : (x_min, x_max, y_min, y_max) the robot's centre keeps body_radius inside, or None.
    allow_reverse : v may be negative (down to -v_max).
    weights : (w_v, w_omega) of the cost |W (u - u_nom)|^2; a small w_omega prefers swerving.
    responsibility : the share of a pair's condition this robot takes (1/2: both run the filter).
    neighbour_limits : the neighbours' limits (default this robot's), for their margins.
    neighbour_localization_error : m, e_j (default this robot's).
    """

    def __init__(
        self,
        limits: ActuatorLimits,
        min_distance: float,
        *,
        look_ahead: float = 0.05,
        look_aside: float = 0.05,
        barrier_gain: float = 10.0,
        period: float = 0.02,
        localization_error: float = 0.0,
        body_radius: float | None = None,
        obstacles: Sequence[Sequence[float]] = (),
        arena: Sequence[float] | None = None,
        allow_reverse: bool = True,
        weights: Sequence[float] = (1.0, 0.1),
        responsibility: float = 0.5,
        neighbour_limits: ActuatorLimits | None = None,
        neighbour_localization_error: float | None = None,
    ):
        args = Fields.arguments(
            min_distance=min_distance,
            look_ahead=look_ahead,
            look_aside=look_aside,
            barrier_gain=barrier_gain,
            period=period,
            localization_error=localization_error,
            body_radius=min_distance / 2 if body_radius is None else body_radius,
            allow_reverse=allow_reverse,
            responsibility=responsibility,
            neighbour_localization_error=(
                localization_error if neighbour_localization_error is None else neighbour_localization_error
            ),
        )
        self.limits = _finite_limits(limits, "limits")
        self.neighbour_limits = _finite_limits(neighbour_limits or limits, "neighbour_limits")
        self.min_distance = args.number("min_distance", positive=True, unit="m")
        self.look_ahead = args.number("look_ahead", positive=True, unit="m")
        self.look_aside = args.number("look_aside", nonnegative=True, unit="m")
        #: m, the point's distance from the wheel axle's centre
        self.reach = math.hypot(self.look_ahead, self.look_aside)
        self._bearing = math.atan2(self.look_aside, self.look_ahead)
        self.period = args.number("period", positive=True, unit="s")
        self.barrier_gain = args.number("barrier_gain", positive=True, maximum=1.0 / self.period, unit="1/s")
        self.localization_error = args.number("localization_error", nonnegative=True, unit="m")
        self.body_radius = args.number("body_radius", nonnegative=True, unit="m")
        self.allow_reverse = args.boolean("allow_reverse")
        self.responsibility = args.number("responsibility", minimum=0.0, maximum=1.0)
        if self.responsibility == 0:
            raise ValueError("responsibility: expected a number in 0..1 above 0, got 0")
        self.neighbour_localization_error = args.number("neighbour_localization_error", nonnegative=True, unit="m")
        self.weights = _weights(weights)
        self.obstacles = _obstacles(obstacles)
        self.arena = _arena(arena)
        self._setup()

    # -- margins --------------------------------------------------------------------------------

    def point_speed(self, limits: ActuatorLimits) -> float:
        """m/s, the top speed of a look-ahead point of a robot with ``limits``."""
        assert limits.v_max is not None and limits.omega_max is not None
        return math.hypot(limits.v_max, self.reach * limits.omega_max)

    def pair_radius(self, age, v_max=None, omega_max=None, error=None, heading_known=True) -> np.ndarray:
        """R_j (m) for neighbours sensed ``age`` s ago (arrays broadcast), the module's formula."""
        if v_max is None and omega_max is None and error is None:
            age = np.asarray(age, dtype=float)
            if heading_known is True:
                return self._radius_known + self._s_j * age
            if heading_known is False:
                return self._radius_unknown + self._v_j * age
            return np.where(heading_known, self._radius_known + self._s_j * age, self._radius_unknown + self._v_j * age)
        nb = self.neighbour_limits
        v_j = np.asarray(nb.v_max if v_max is None else v_max, dtype=float)
        w_j = np.asarray(nb.omega_max if omega_max is None else omega_max, dtype=float)
        e_j = np.asarray(self.neighbour_localization_error if error is None else error, dtype=float)
        ahead, T = self.reach, self.period
        s_j = np.hypot(v_j, ahead * w_j)
        spread = np.where(heading_known, s_j * np.asarray(age, dtype=float), ahead + v_j * np.asarray(age, dtype=float))
        hold = (self._s_i + s_j) * T + (self._bend_i + w_j * s_j) * T * T / 2
        return self.min_distance + 2 * ahead + self.localization_error + e_j + spread + hold

    def _setup(self) -> None:
        lim = self.limits
        assert lim.v_max is not None and lim.omega_max is not None
        self._s_i = self.point_speed(lim)
        self._bend_i = lim.omega_max * self._s_i
        nb = self.neighbour_limits
        assert nb.v_max is not None and nb.omega_max is not None
        self._s_j, self._v_j = self.point_speed(nb), nb.v_max
        self._radius_known = float(self.pair_radius(0.0, nb.v_max, nb.omega_max, None, True))
        self._radius_unknown = float(self.pair_radius(0.0, nb.v_max, nb.omega_max, None, False))
        ahead, T = self.reach, self.period
        own = self.localization_error + self._s_i * T + self._bend_i * T * T / 2
        self._obstacle_inset = self.body_radius + ahead + own
        self._obstacle_radius = self.obstacles[:, 2] + self._obstacle_inset
        self._obstacle_r2 = self._obstacle_radius**2
        self._obstacle_gain = np.full(len(self.obstacles), self.barrier_gain)
        if self.arena is not None:
            inset = self.body_radius + ahead + own
            x_min, x_max, y_min, y_max = self.arena
            if x_max - x_min <= 2 * inset or y_max - y_min <= 2 * inset:
                raise ValueError(f"arena: narrower than twice the robot's inset of {inset:.3f} m")
            self._arena_bounds = np.array([x_max - inset, -(x_min + inset), y_max - inset, -(y_min + inset)])
        wv, ww = self.weights
        # the actuator box in z = W u: rows of A_z z <= b_z with unit normals
        v_low = lim.v_max if self.allow_reverse else 0.0
        self._inverse_weights = np.array([1.0 / wv, 1.0 / ww])
        self._box_A = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        self._box_b = np.array([wv * lim.v_max, wv * v_low, ww * lim.omega_max, ww * lim.omega_max])
        self._v_bounds = (-v_low, lim.v_max)
        self._reach = np.array([lim.v_max, lim.omega_max])  # the most a row can ask within the box
        self._omega_bounds = (-lim.omega_max, lim.omega_max)

    # -- the filter -----------------------------------------------------------------------------

    def filter(
        self,
        pose,
        v: float,
        omega: float,
        positions=None,
        headings=None,
        ages=None,
        *,
        v_max=None,
        omega_max=None,
        errors=None,
        spacings=None,
        circulate: float = 0.0,
        sensed=None,
    ) -> SafetyResult:
        """The safe command nearest (v, omega) for a robot at ``pose`` = (x, y, phi).

        ``positions`` (K, 2): the neighbours' sensed centres; ``headings`` (K,): theirs (NaN where
        unknown; None: all unknown); ``ages`` (K,): s since each was sensed (None: 0); ``v_max``,
        ``omega_max``, ``errors`` (K,): per-neighbour limits and localization errors (None: the
        constructor's); ``spacings`` (K,): m added to ``min_distance`` for each neighbour (a team
        of robots of different sizes, :class:`cmas_common.safety_layer.TeamBodies`; None: 0).
        Labels ``robot k`` in ``active`` index these arrays. ``circulate`` (m/s,
        >= 0): where the nominal pushes into a barrier, the QP projects the right-hand rule's
        command at that speed instead (:func:`circulation`, a deadlock breaker's); the result's
        changes are against the (v, omega) given. ``sensed`` (C, 3): circles (x, y, radius) seen
        this step (a range scan, :func:`cmas_common.scan.scan_circles` and ``to_world``), kept
        clear like the static obstacles; labels ``sensed k``.
        """
        A, b, rows = self._rows(pose, positions, headings, ages, v_max, omega_max, errors, sensed, spacings)
        count = len(b)
        v_lo, v_hi = self._v_bounds
        w_lo, w_hi = self._omega_bounds
        if circulate > 0 and count:
            turned = circulation(A, b, (v, omega), float(pose[2]), self.look_ahead, self.look_aside, circulate)
            if turned is not None:
                v_turned, omega_turned = turned
                result = self.filter(pose, v_turned, omega_turned, positions, headings, ages, v_max=v_max,
                                     omega_max=omega_max, errors=errors, spacings=spacings, sensed=sensed)  # fmt: skip
                return self._result(v, omega, result.v, result.omega, result.active, result.slack, result.constraints)
        if count == 0 or not (A @ (v, omega) > b).any():
            v_out = v if v_lo <= v <= v_hi else min(max(v, v_lo), v_hi)
            w_out = omega if w_lo <= omega <= w_hi else min(max(omega, w_lo), w_hi)
            if v_out is v and w_out is omega:
                return SafetyResult(v, omega, False, 0.0, 0.0, 0.0, (), False, 0.0, count)
            if count == 0 or not (A @ (v_out, w_out) > b).any():
                hits = (v_out == v_hi, v_out == v_lo, w_out == w_hi, w_out == w_lo)
                active = tuple(n for n, hit in zip(_BOX_NAMES, hits, strict=True) if hit)
                return self._result(v, omega, float(v_out), float(w_out), active, 0.0, count)
        wv, ww = self.weights
        Az = A * self._inverse_weights
        norms = np.sqrt(Az[:, 0] * Az[:, 0] + Az[:, 1] * Az[:, 1])
        norms[norms == 0] = 1.0
        Az /= norms[:, None]
        bz = b / norms
        A_all = np.concatenate([self._box_A, Az])
        b_all = np.concatenate([self._box_b, bz])
        z_nom = np.array([wv * v, ww * omega])
        z = closest_point(A_all, b_all, z_nom)
        slack = 0.0
        if z is None:  # the command nearest nominal among the least violating ones
            slack, z = least_violation(self._box_A, self._box_b, Az, bz, z_nom)
            b_all = np.concatenate([self._box_b, bz + slack + _TOL * (1 + abs(slack))])
        residual = A_all @ z - b_all
        tight = np.flatnonzero(residual >= -1e-6 * (1.0 + np.abs(b_all)))
        k = 0 if positions is None else len(positions)
        names = self._names(k, rows[tight[tight >= 4] - 4], 0 if sensed is None else len(sensed))
        active = tuple(_BOX_NAMES[t] for t in tight if t < 4) + tuple(names)
        return self._result(v, omega, float(z[0] / wv), float(z[1] / ww), active, float(slack), count)

    def _result(self, v, omega, v_out, w_out, active, slack, count) -> SafetyResult:
        dv, dw = v_out - v, w_out - omega
        change = math.hypot(self.weights[0] * dv, self.weights[1] * dw)
        changed = dv != 0 or dw != 0
        return SafetyResult(v_out, w_out, changed, dv, dw, change, active, slack > 0, slack, count)

    def _rows(self, pose, positions, headings, ages, v_max, omega_max, errors, sensed=None, spacings=None):
        """The safety rows A u <= b (u-space) that can bind within the box, and their indices in
        the order robots, obstacles, sensed circles, arena (:meth:`_names`)."""
        x, y, phi = (float(c) for c in pose)
        c, s = math.cos(phi), math.sin(phi)
        ahead, aside, gamma = self.look_ahead, self.look_aside, self.barrier_gain
        p = np.array([x + ahead * c + aside * s, y + ahead * s - aside * c])
        jx, jy = aside * c - ahead * s, ahead * c + aside * s  # d p / d omega
        parts_d, parts_r2, parts_gain = [], [], []
        k = 0 if positions is None else len(positions)
        if k:
            q = np.asarray(positions, dtype=float).reshape(k, 2)
            age = np.zeros(k) if ages is None else np.asarray(ages, dtype=float).reshape(k)
            known: bool | np.ndarray = False
            if headings is not None:
                heading = np.asarray(headings, dtype=float).reshape(k, 1)
                known = bool(np.isfinite(heading).all()) or np.isfinite(heading[:, 0])
                if known is True:
                    q = q + self.reach * np.cos(heading - self._bearing - _QUARTER)  # their points
                elif isinstance(known, np.ndarray):
                    q = q + np.where(
                        known[:, None],
                        self.reach * np.cos(np.where(known[:, None], heading, 0.0) - self._bearing - _QUARTER),
                        0.0,
                    )
            radius = self.pair_radius(age, v_max, omega_max, errors, known)
            if spacings is not None:
                radius = radius + np.asarray(spacings, dtype=float).reshape(k)
            parts_d.append(p - q)
            parts_r2.append(radius * radius)
            parts_gain.append(np.full(k, gamma * self.responsibility))
        if len(self.obstacles):
            parts_d.append(p - self.obstacles[:, :2])
            parts_r2.append(self._obstacle_r2)
            parts_gain.append(self._obstacle_gain)
        if sensed is not None and len(sensed):
            seen = np.asarray(sensed, dtype=float).reshape(-1, 3)
            parts_d.append(p - seen[:, :2])
            parts_r2.append((seen[:, 2] + self._obstacle_inset) ** 2)
            parts_gain.append(np.full(len(seen), gamma))
        if self.arena is not None:
            px, py = p
            arena_A = np.array([[c, jx], [-c, -jx], [s, jy], [-s, -jy]])
            arena_b = gamma * (self._arena_bounds - (px, -px, py, -py))
        if parts_d:
            d = parts_d[0] if len(parts_d) == 1 else np.concatenate(parts_d)
            r2 = parts_r2[0] if len(parts_r2) == 1 else np.concatenate(parts_r2)
            gain = parts_gain[0] if len(parts_gain) == 1 else np.concatenate(parts_gain)
            A = d @ np.array([[-2.0 * c, -2.0 * jx], [-2.0 * s, -2.0 * jy]])
            b = gain * ((d * d).sum(axis=1) - r2)
            if self.arena is not None:
                A, b = np.concatenate([A, arena_A]), np.concatenate([b, arena_b])
        elif self.arena is not None:
            A, b = arena_A, arena_b
        else:
            return _NO_ROWS, _NO_BOUNDS, _NO_INDEX
        reach = np.abs(A) @ self._reach
        if not self.allow_reverse:  # v in [0, v_max]: a row with a_v < 0 gains nothing from v
            reach = reach - np.maximum(-A[:, 0], 0.0) * self._reach[0]
        keep = np.flatnonzero(reach > b)
        if len(keep) == len(b):
            return A, b, keep
        return A[keep], b[keep], keep

    def _names(self, k: int, rows: np.ndarray, n_sensed: int = 0) -> list[str]:
        """The names of the kept rows (``robot j``, ``obstacle j``, ``sensed j``, ``arena ...``)."""
        n_obs = len(self.obstacles)
        out = []
        for r in rows.tolist():
            if r < k:
                out.append(f"robot {r}")
            elif r < k + n_obs:
                out.append(f"obstacle {r - k}")
            elif r < k + n_obs + n_sensed:
                out.append(f"sensed {r - k - n_obs}")
            else:
                out.append(_ARENA_NAMES[r - k - n_obs - n_sensed])
        return out

    def __repr__(self) -> str:
        return (
            f"SafetyFilter(limits={self.limits}, min_distance={self.min_distance}, look_ahead={self.look_ahead}, "
            f"barrier_gain={self.barrier_gain}, period={self.period}, obstacles={len(self.obstacles)}, "
            f"arena={self.arena})"
        )


def circulation(A, b, u_nominal, heading: float, look_ahead: float, look_aside: float, speed: float):
    """The command (v, omega) that moves the look-ahead point at ``speed`` m/s along the barriers
    the nominal command ``u_nominal`` pushes into (the rows of A u <= b it violates), by the
    right-hand rule: each blocker kept on the robot's left, so passed counter-clockwise round it;
    None where the nominal violates no row or the tangents cancel.

    Row k reads g_k . p' <= b_k with g_k = J^-T a_k pointing into its blocker; its tangent is g_k
    turned a quarter turn clockwise. The unit tangents of the violated rows are summed, scaled to
    ``speed`` and mapped back by J^-1. Two robots of a pair that both apply it turn their relative
    position the same way (counter-clockwise): the rule is consistent.
    """
    violated = A @ np.asarray(u_nominal, dtype=float) > b
    if not violated.any():
        return None
    c, s = math.cos(heading), math.sin(heading)
    jx, jy = look_aside * c - look_ahead * s, look_ahead * c + look_aside * s
    J = np.array([[c, jx], [s, jy]])
    g = np.linalg.solve(J.T, A[violated].T).T  # (m, 2), each towards its blocker
    norms = np.hypot(g[:, 0], g[:, 1])
    g = g[norms > 0] / norms[norms > 0, None]
    tangent = np.array([g[:, 1].sum(), -g[:, 0].sum()])  # each g turned clockwise
    size = math.hypot(tangent[0], tangent[1])
    if size < 1e-9:
        return None
    u = np.linalg.solve(J, tangent * (speed / size))
    return float(u[0]), float(u[1])


class DeadlockBreaker:
    """A :class:`SafetyFilter` with the right-hand rule switched on when the robot is stuck.

    Stuck: a safety row (a robot, an obstacle, the arena) tight at the command for ``patience`` s
    on end while the caller's ``error`` (its distance to its goal, if given) has stayed at least
    ``engage`` m and has not fallen by ``progress`` m (a robot held a little off its goal by a
    margin, stale news for instance, is not stuck: circulating would only take it away). Then every call passes ``circulate = speed`` to the filter (where the nominal
    pushes into a barrier, it is replaced by a motion along the blocking barriers), until no safety
    row has been tight for ``release`` s. The filter stays the last thing: its QP and constraints
    are unchanged, only the command it projects moves, so the safety guarantee is the filter's.

    One per robot (it keeps the robot's history); ``steps`` counts the calls that circulated.
    """

    def __init__(
        self,
        safety: SafetyFilter,
        *,
        patience: float = 1.0,
        release: float = 1.0,
        speed: float | None = None,
        progress: float = 0.05,
        engage: float = 0.2,
    ):
        assert safety.limits.v_max is not None
        args = Fields.arguments(
            patience=patience,
            release=release,
            speed=0.5 * safety.limits.v_max if speed is None else speed,
            progress=progress,
            engage=engage,
        )
        self.safety = safety
        self.patience = args.number("patience", positive=True, unit="s")
        self.release = args.number("release", positive=True, unit="s")
        self.speed = args.number("speed", positive=True, unit="m/s")
        self.progress = args.number("progress", nonnegative=True, unit="m")
        self.engage = args.number("engage", nonnegative=True, unit="m")
        self.circulating = False
        self.steps = 0
        self._bound = self._free = 0.0
        self._start_error: float | None = None

    def filter(self, pose, v: float, omega: float, positions=None, headings=None, ages=None, *, error=None, **kw):
        """:meth:`SafetyFilter.filter`, circulating while stuck; ``error`` m (optional): how far
        the robot is from its goal."""
        circulate = self.speed if self.circulating else 0.0
        result = self.safety.filter(pose, v, omega, positions, headings, ages, circulate=circulate, **kw)
        self.steps += self.circulating
        self._update(any(not name.startswith(("v_", "omega_")) for name in result.active), error)
        return result

    def _update(self, bound: bool, error) -> None:
        T = self.safety.period
        if error is not None and error < self.engage:
            bound = False  # near its goal: held off it, not stuck
        if not bound:
            self._bound, self._free = 0.0, self._free + T
            self.circulating = self.circulating and self._free < self.release - 1e-9
            return
        if self._bound == 0.0:
            self._start_error = error
        self._bound, self._free = self._bound + T, 0.0
        if self.circulating or self._bound < self.patience - 1e-9:
            return
        start = self._start_error
        if error is not None and start is not None and start - error >= self.progress:
            self._bound, self._start_error = T, error  # progressing: a new window
            return
        self.circulating = True


def _finite_limits(limits, name: str) -> ActuatorLimits:
    if not isinstance(limits, ActuatorLimits):
        raise ValueError(f"{name}: expected ActuatorLimits, got {limits!r}")
    for bound in ("v_max", "omega_max"):
        value = getattr(limits, bound)
        if value is None or not math.isfinite(value):
            raise ValueError(f"{name}.{bound}: the safety filter needs a finite bound, got {value!r}")
    return limits


def _weights(weights) -> tuple[float, float]:
    try:
        w_v, w_omega = weights
    except (TypeError, ValueError):
        raise ValueError(f"weights: expected (w_v, w_omega), got {weights!r}") from None
    args = Fields.arguments(**{"weights[0]": w_v, "weights[1]": w_omega})
    return args.number("weights[0]", positive=True), args.number("weights[1]", positive=True)


def _obstacles(obstacles) -> np.ndarray:
    out = []
    for k, item in enumerate(obstacles):
        name = f"obstacles[{k}]"
        try:
            x, y, r = item
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected (x, y, radius), got {item!r}") from None
        f = Fields.arguments(x=x, y=y, radius=r)
        f.where = name
        out.append((f.number("x"), f.number("y"), f.number("radius", positive=True, unit="m")))
    return np.array(out, dtype=float).reshape(-1, 3)


def _arena(arena) -> tuple[float, float, float, float] | None:
    if arena is None:
        return None
    try:
        x_min, x_max, y_min, y_max = arena
    except (TypeError, ValueError):
        raise ValueError(f"arena: expected (x_min, x_max, y_min, y_max), got {arena!r}") from None
    f = Fields.arguments(x_min=x_min, x_max=x_max, y_min=y_min, y_max=y_max)
    f.where = "arena"
    values = tuple(f.number(k) for k in ("x_min", "x_max", "y_min", "y_max"))
    if values[1] <= values[0] or values[3] <= values[2]:
        raise ValueError(f"arena: expected x_min < x_max and y_min < y_max, got {tuple(arena)!r}")
    return values  # type: ignore[return-value]
