"""Exact small problems in the plane (ROS-free): the projection onto a convex polygon and the
least largest violation of a set of half-planes within a box, by their vertices. The safety
filter's QP in (v, omega) is one of them (:mod:`cmas_common.safety`)."""

from __future__ import annotations

import functools
import itertools

import numpy as np

__all__ = ["TOL", "closest_point", "least_violation"]

#: The slack a constraint is met with (the numbers are O(1): weighted m/s and rad/s).
TOL = 1e-9


def closest_point(A: np.ndarray, b: np.ndarray, z0: np.ndarray) -> np.ndarray | None:
    """The point of {z : A z <= b} (A (m, 2) with unit rows) nearest z0, or None if it is empty.

    Exact. No feasible point is nearer than the largest violation r_i* of z0, so the projection
    onto the most violated edge, if feasible, is the optimum; otherwise the optimum is the meeting
    point of two edges, one of them violated by z0 (KKT), and every such pair is formed at once and
    the nearest feasible meeting point returned.
    """
    r = A @ z0 - b
    worst = int(r.argmax())
    if r[worst] <= TOL:
        return z0
    single = z0 - r[worst] * A[worst]
    if (A @ single - b).max() <= TOL:
        return single
    violated = r > TOL
    ax, ay = A[:, 0], A[:, 1]
    vx, vy, vb = ax[violated, None], ay[violated, None], b[violated, None]
    det = vx * ay - vy * ax
    det[np.abs(det) < 1e-12] = np.nan  # parallel edges meet nowhere: nan fails every check below
    zx = ((vb * ay - vy * b) / det).ravel()
    zy = ((vx * b - vb * ax) / det).ravel()
    feasible = (zx[:, None] * ax + zy[:, None] * ay - b <= TOL).all(axis=1)
    if not feasible.any():
        return None
    cost = (zx - z0[0]) ** 2 + (zy - z0[1]) ** 2
    cost[~feasible] = np.inf
    best = int(cost.argmin())
    return np.array([zx[best], zy[best]])


def least_violation(box_A, box_b, A, b, z0=None) -> tuple[float, np.ndarray]:
    """min over z in the box {box_A z <= box_b} of the largest violation max(A z - b, 0) (A with
    unit rows), and a z that reaches it: (t*, z*), z* the one nearest ``z0`` if given. Exact.

    f(z) = max_k (a_k z - b_k) is convex and piecewise linear, so its minimum over the box is at
    a vertex of the arrangement: a corner of the box, a point of a box edge where two rows of f
    are equal, or a point where three rows are. Every such point is formed at once (2 x 2
    systems by Cramer's rule), those inside the box kept, and f evaluated at each: the least is
    t*. The set where f = t* is a point or a segment (f is constant on no open set: no row is
    zero) whose ends are among those points, so the point of it nearest z0 is the projection of
    z0 onto the segment between the extreme ones. (The LP min t s.t. A z - t <= b,
    box_A z <= box_b, t >= 0 by its vertices, without forming the triples of its rows.)
    """
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    hard_i, hard_j, soft_h, soft_i, soft_j, tri_i, tri_j, tri_k = _arrangement(len(box_A), len(A))
    # rows of the 2 x 2 systems P z = q: box edge pairs, a box edge and a ridge, two ridges
    P1 = np.concatenate([box_A[hard_i], box_A[soft_h], A[tri_i] - A[tri_j]])
    q1 = np.concatenate([box_b[hard_i], box_b[soft_h], b[tri_i] - b[tri_j]])
    P2 = np.concatenate([box_A[hard_j], A[soft_i] - A[soft_j], A[tri_i] - A[tri_k]])
    q2 = np.concatenate([box_b[hard_j], b[soft_i] - b[soft_j], b[tri_i] - b[tri_k]])
    det = P1[:, 0] * P2[:, 1] - P1[:, 1] * P2[:, 0]
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    z = np.column_stack([(q1 * P2[:, 1] - q2 * P1[:, 1]) / det, (P1[:, 0] * q2 - P2[:, 0] * q1) / det])
    scale = TOL * (1.0 + float(np.max(np.abs(box_b))))
    inside = ok & ((z @ box_A.T - box_b) <= scale).all(axis=1)
    z = z[inside]
    worst = (z @ A.T - b).max(axis=1)
    best = int(np.argmin(worst))
    t = float(worst[best])
    if z0 is None:
        return max(t, 0.0), z[best]
    return max(t, 0.0), _nearest_on_hull(z[worst <= t + TOL * (1.0 + abs(t))], np.asarray(z0, dtype=float))


def _nearest_on_hull(points: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """The point nearest z0 of the segment spanned by ``points`` (collinear, or one point)."""
    spread = points - points[0]
    far = int(np.argmax((spread * spread).sum(axis=1)))
    direction = spread[far]
    length2 = float(direction @ direction)
    if length2 < 1e-24:
        return points[0]
    along = spread @ direction / length2
    low, high = points[int(np.argmin(along))], points[int(np.argmax(along))]
    span = high - low
    share = min(max(float((z0 - low) @ span) / float(span @ span), 0.0), 1.0)
    return low + share * span


@functools.lru_cache(maxsize=64)
def _arrangement(hard: int, soft: int) -> tuple[np.ndarray, ...]:
    """Index arrays of :func:`least_violation`'s candidate points for ``hard`` box rows and
    ``soft`` rows: pairs of box rows, (box row, pair of rows), triples of rows."""
    hard_i, hard_j = np.triu_indices(hard, 1)
    pair_i, pair_j = np.triu_indices(soft, 1)
    soft_h = np.repeat(np.arange(hard), len(pair_i))
    soft_i, soft_j = np.tile(pair_i, hard), np.tile(pair_j, hard)
    triples = np.array(list(itertools.combinations(range(soft), 3)), dtype=int).reshape(-1, 3)
    return hard_i, hard_j, soft_h, soft_i, soft_j, triples[:, 0], triples[:, 1], triples[:, 2]
