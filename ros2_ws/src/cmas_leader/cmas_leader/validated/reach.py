"""Every trajectory from a start box, enclosed period by period until it is inside an invariant set.

The set of errors x = (e_x, e_y, theta) at control instant k is held as pieces, each a
parallelepiped {c + A u : u in U} (c (3,), A (3, 3) floats, U an interval box): Lohner's form,
which turns with the error instead of wrapping it in ever larger axis-aligned boxes. One period
maps a piece by the mean value form of :func:`cmas_leader.validated.sampled_loop.pose_error_step`
in u (an interval jet over U, so the saturation's kinks are inside the slopes):

    f(c + A u) in f(c + A u0) + J(U) (u - u0),   u0 = mid U,
    c' = mid f(c + A u0),  A' = an orthonormal basis along mid J(U),
    U' = A'^-1 (f(c + A u0) - c') + (A'^-1 J(U)) (U - u0),

with A'^-1 enclosed by the adjugate over the determinant in interval arithmetic. A piece whose
enclosure grows wider than ``split_width`` (any coordinate of its box hull) is halved along its
widest direction. The first map is the start pose box to the error (eq. 13) at t = 0, the same way.
A piece enters when its every point is proved inside the set S_c of the invariance proof
(cos theta > 0 and V <= c, by the mean value form of V); from then on the invariance proof holds
it. The start box is covered when every piece has entered within the horizon.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cmas_leader.validated.interval import Interval, Jet, cos, sin
from cmas_leader.validated.invariance import quadratic
from cmas_leader.validated.sampled_loop import SampledLoop, pose_error_step

__all__ = ["Pieces", "ReachResult", "start_pieces", "reach", "interval_inverse", "contains"]


@dataclass(frozen=True)
class Pieces:
    """n parallelepipeds: ``centre`` (n, 3), ``basis`` (n, 3, 3), ``box`` Interval (n, 3); ``origin``
    (n,) the start sub-box each came from."""

    centre: np.ndarray
    basis: np.ndarray
    box: Interval
    origin: np.ndarray
    inside: np.ndarray | None = None  # (n, levels) True once a piece was proved in an outer level

    def __len__(self) -> int:
        return len(self.centre)

    def take(self, mask: np.ndarray) -> Pieces:
        inside = None if self.inside is None else self.inside[mask]
        return Pieces(self.centre[mask], self.basis[mask], self.box[mask], self.origin[mask], inside)

    def hull(self) -> Interval:
        """The axis-aligned box around each piece (n, 3)."""
        return _affine(self.centre, self.basis, self.box)


def _affine(centre: np.ndarray, basis: np.ndarray, u: Any) -> Any:
    """c + A u for u generic (a list of three columns, or an Interval (n, 3))."""
    cols = [u[:, j] for j in range(3)] if isinstance(u, Interval) else u
    rows = [centre[:, i] + sum((basis[:, i, j] * cols[j] for j in range(3)), start=0.0 * cols[0]) for i in range(3)]
    if isinstance(u, Interval):
        return Interval(np.column_stack([r.lo for r in rows]), np.column_stack([r.hi for r in rows]))
    return rows


def contains(pieces: Pieces, points: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
    """(m,) True where a point (m, 3) lies in some piece (solved in floats, to ``tolerance``)."""
    u = np.linalg.solve(pieces.basis[:, None, :, :], (points[None, :, :] - pieces.centre[:, None, :])[..., None])[
        ..., 0
    ]
    lo, hi = pieces.box.lo[:, None, :] - tolerance, pieces.box.hi[:, None, :] + tolerance
    return np.any(np.all((u >= lo) & (u <= hi), axis=2), axis=0)


def interval_inverse(matrix: Interval) -> Interval:
    """An enclosure of the inverses of (n, 3, 3) matrices: adjugate over determinant; the whole line
    where the determinant's enclosure holds 0."""
    m = [[matrix[:, i, j] for j in range(3)] for i in range(3)]
    cof = [
        [
            m[(i + 1) % 3][(j + 1) % 3] * m[(i + 2) % 3][(j + 2) % 3]
            - m[(i + 1) % 3][(j + 2) % 3] * m[(i + 2) % 3][(j + 1) % 3]
            for j in range(3)
        ]
        for i in range(3)
    ]
    det = m[0][0] * cof[0][0] + m[0][1] * cof[0][1] + m[0][2] * cof[0][2]
    inverse_det = det.reciprocal()
    entries = [[cof[j][i] * inverse_det for j in range(3)] for i in range(3)]
    lo = np.stack([np.stack([e.lo for e in row], axis=-1) for row in entries], axis=-2)
    hi = np.stack([np.stack([e.hi for e in row], axis=-1) for row in entries], axis=-2)
    return Interval(lo, hi)


def _interval_matmul(a: Interval, b: Interval) -> Interval:
    """(n, 3, 3) @ (n, 3, k) in interval arithmetic."""
    terms = [a[:, :, j : j + 1] * b[:, j : j + 1, :] for j in range(3)]
    total = terms[0] + terms[1] + terms[2]
    return total


def map_pieces(function: Callable[..., tuple[Any, Any, Any]], pieces: Pieces) -> Pieces:
    """One Lohner step of ``function`` (three generic arguments to three values), module docstring."""
    u_mid = pieces.box.mid
    jets = function(*_affine(pieces.centre, pieces.basis, Jet.variables(pieces.box)))
    at_mid = function(*_affine(pieces.centre, pieces.basis, [Interval(u_mid[:, j]) for j in range(3)]))
    lo = np.stack([j.derivative.lo for j in jets], axis=1)
    hi = np.stack([j.derivative.hi for j in jets], axis=1)
    slopes = Interval(lo, hi)  # (n, 3 outputs, 3 inputs)
    f_mid = Interval(np.column_stack([v.lo for v in at_mid]), np.column_stack([v.hi for v in at_mid]))
    centre = f_mid.mid
    direction = slopes.mid * np.maximum(pieces.box.rad, 1e-300)[:, None, :]
    basis = np.linalg.qr(direction)[0]
    inverse = interval_inverse(Interval(basis))
    shift = _interval_matmul(inverse, (f_mid - centre)[:, :, None])[:, :, 0]
    spread = _interval_matmul(_interval_matmul(inverse, slopes), (pieces.box - u_mid)[:, :, None])[:, :, 0]
    return Pieces(centre, basis, shift + spread, pieces.origin, pieces.inside)


def split_wide(pieces: Pieces, width: float) -> Pieces:
    """Halve every piece whose box hull is wider than ``width``, along its widest direction."""
    hull = pieces.hull()
    wide = np.any(hull.hi - hull.lo > width, axis=1)
    if not wide.any():
        return pieces
    keep, halve = pieces.take(~wide), pieces.take(wide)
    both = (
        None
        if halve.inside is None or keep.inside is None
        else np.concatenate([keep.inside, halve.inside, halve.inside])
    )
    extent = np.abs(halve.basis) * (halve.box.hi - halve.box.lo)[:, None, :]
    axis = extent.max(axis=1).argmax(axis=1)
    rows = np.arange(len(halve))
    mid = halve.box.mid[rows, axis]
    first_hi, second_lo = halve.box.hi.copy(), halve.box.lo.copy()
    first_hi[rows, axis], second_lo[rows, axis] = mid, mid
    halves = Pieces(
        np.concatenate([halve.centre, halve.centre]),
        np.concatenate([halve.basis, halve.basis]),
        Interval(np.concatenate([halve.box.lo, second_lo]), np.concatenate([first_hi, halve.box.hi])),
        np.concatenate([halve.origin, halve.origin]),
    )
    return Pieces(
        np.concatenate([keep.centre, halves.centre]),
        np.concatenate([keep.basis, halves.basis]),
        Interval(np.concatenate([keep.box.lo, halves.box.lo]), np.concatenate([keep.box.hi, halves.box.hi])),
        np.concatenate([keep.origin, halves.origin]),
        both,
    )


def start_pieces(reference_pose: np.ndarray, pose_low: np.ndarray, pose_high: np.ndarray, splits: int) -> Pieces:
    """The errors at t = 0 of every pose in the box [pose_low, pose_high] (x, y, phi), the box cut
    into ``splits`` parts along each axis; the reference's pose is a point (enclosed)."""
    edges = [np.linspace(lo, hi, splits + 1) for lo, hi in zip(pose_low, pose_high)]
    grid = np.stack(np.meshgrid(*[np.arange(splits)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    lo = np.column_stack([edges[d][grid[:, d]] for d in range(3)])
    hi = np.column_stack([edges[d][grid[:, d] + 1] for d in range(3)])
    n = len(grid)
    poses = Pieces(
        0.5 * (lo + hi), np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), Interval(lo, hi) - 0.5 * (lo + hi), np.arange(n)
    )
    x_r, y_r, phi_r = (Interval(np.nextafter(v, -np.inf), np.nextafter(v, np.inf)) for v in reference_pose)

    def pose_to_error(x: Any, y: Any, phi: Any) -> tuple[Any, Any, Any]:
        c, s = cos(phi), sin(phi)
        dx, dy = x_r - x, y_r - y
        return c * dx + s * dy, c * dy - s * dx, phi_r - phi

    return map_pieces(pose_to_error, poses)


@dataclass
class ReachResult:
    """``covered``; per start sub-box the period it entered (-1: never) and V's bound there;
    ``pieces_max`` the most pieces held at once; ``reason`` when not covered; ``history`` the
    pieces at every period (kept only when asked, for the soundness tests)."""

    covered: bool
    entry_step: np.ndarray
    entry_value: np.ndarray
    entry_heading: np.ndarray  # (origins, 2): the unwrapped theta's bounds at entry
    pieces_max: int
    reason: str = ""
    failing_origins: list[int] = field(default_factory=list)
    history: list[Pieces] = field(default_factory=list)
    outer_entry: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))


def entered(pieces: Pieces, P: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """(inside S_c proved (n,), upper bound of V on each piece (n,))."""
    x = _affine(pieces.centre, pieces.basis, Jet.variables(pieces.box))
    u_mid = pieces.box.mid
    x_mid = _affine(pieces.centre, pieces.basis, [Interval(u_mid[:, j]) for j in range(3)])
    value = quadratic(P, (x[0], x[1], sin(x[2])))
    at_mid = quadratic(P, (x_mid[0], x_mid[1], sin(x_mid[2])))
    spread = value.derivative * (pieces.box - u_mid)
    upper = np.minimum(value.value.hi, (at_mid + spread[:, 0] + spread[:, 1] + spread[:, 2]).hi)
    heading = cos(x[2].value).lo > 0
    return heading & (upper <= level), upper


def reach(
    loop: SampledLoop,
    start: Pieces,
    P: np.ndarray,
    level: float,
    max_steps: int,
    split_width: float = 0.02,
    max_pieces: int = 4000,
    record: bool = False,
    outer: tuple[float, ...] = (),
) -> ReachResult:
    """Map ``start`` period by period (splitting what grows wider than ``split_width``) until every
    piece has entered S_c = {cos theta > 0, V <= level}, or ``max_steps`` periods, or more than
    ``max_pieces`` pieces at once. ``outer``: larger levels of the same V whose entry periods are
    wanted too (``outer_entry``: the first period by which every piece has been inside one; the
    invariance of that level keeps it there)."""
    n_origins = int(start.origin.max()) + 1
    outer_entry = np.full(len(outer), -1)
    start = Pieces(start.centre, start.basis, start.box, start.origin, np.zeros((len(start), len(outer)), dtype=bool))
    entry_step = np.full(n_origins, -1)
    entry_value = np.zeros(n_origins)
    heading = np.column_stack((np.full(n_origins, np.inf), np.full(n_origins, -np.inf)))
    pieces, most, history = start, len(start), []
    step_map = lambda x, y, t: pose_error_step(loop, x, y, t)  # noqa: E731
    for k in range(max_steps + 1):
        if record:
            history.append(pieces)
        inside, upper = entered(pieces, P, level)
        pieces = _mark_outer(pieces, P, outer, outer_entry, k)
        hull = pieces.hull()
        for origin in np.unique(pieces.origin[inside]):  # a start part enters when its last piece does
            mine = inside & (pieces.origin == origin)
            entry_value[origin] = max(entry_value[origin], upper[mine].max())
            heading[origin] = (
                min(heading[origin, 0], hull.lo[mine, 2].min()),
                max(heading[origin, 1], hull.hi[mine, 2].max()),
            )
        pieces = pieces.take(~inside)
        left = set(pieces.origin.tolist())
        for origin in set(range(n_origins)) - left:
            if entry_step[origin] < 0:
                entry_step[origin] = k
        if not len(pieces):
            return ReachResult(True, entry_step, entry_value, heading, most, history=history, outer_entry=outer_entry)
        if k == max_steps:
            break
        with np.errstate(invalid="ignore", over="ignore"):
            pieces = split_wide(map_pieces(step_map, pieces), split_width)
        most = max(most, len(pieces))
        if len(pieces) > max_pieces or not np.all(np.isfinite(pieces.box.lo) & np.isfinite(pieces.box.hi)):
            why = f"the enclosure needs more than {max_pieces} pieces at period {k + 1} (it grows faster than splitting narrows it)"
            if len(pieces) <= max_pieces:
                why = f"the enclosure is unbounded at period {k + 1}"
            return ReachResult(
                False,
                entry_step,
                entry_value,
                heading,
                most,
                why,
                sorted(set(pieces.origin.tolist())),
                history,
                outer_entry,
            )
    why = f"not every piece is inside the invariant set after {max_steps} periods"
    return ReachResult(
        False, entry_step, entry_value, heading, most, why, sorted(set(pieces.origin.tolist())), history, outer_entry
    )


def _mark_outer(pieces: Pieces, P: np.ndarray, outer: tuple[float, ...], outer_entry: np.ndarray, k: int) -> Pieces:
    """Flag the pieces proved inside each outer level; record the period when all are."""
    if not outer or pieces.inside is None:
        return pieces
    flags = pieces.inside.copy()
    for j, level in enumerate(outer):
        if outer_entry[j] < 0:
            flags[:, j] |= entered(pieces, P, level)[0]
            if flags[:, j].all():
                outer_entry[j] = k
    return Pieces(pieces.centre, pieces.basis, pieces.box, pieces.origin, flags)
