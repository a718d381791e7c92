"""A level set of the bounded design's V is invariant for the real loop, V falling every period.

V(s) = s^T P s, s = (e_x, e_y, e_s), P = Q^-1 of the gain file's certificate (the float matrix
numpy's inverse gives: V is that function exactly). The set is S_c = {V(s) <= c, cos theta > 0}.
Claim, for the one-period map H of :mod:`cmas_leader.validated.sampled_loop` (saturated, sampled,
full bilinear model, the reference's twist): for every s in S_c,

    V(H(s)) <= (1 - gamma) V(s)   and   cos theta' > 0,

so S_c is forward invariant and V decays by the factor 1 - gamma per period. The proof is a cover
of S_c in the coordinates z = M^-1 s (M the Cholesky factor of Q, so V is about |z|^2), every
part checked in outward-rounded interval arithmetic:

1. ``containment``: S_c lies in the cube [-R, R]^3 of z: M^T P M - (c / R^2) I > 0 (Sylvester's
   criterion on the interval matrix);
2. ``near zero``: on the cube B0 = [-b, b]^3 around z = 0, H(Mz) = J z for some J in the interval
   Jacobian J(B0) (mean value theorem along [0, z]; H(0) = 0 exactly, the reference is a fixed
   point), and (1 - gamma) M^T P M - J^T P J > 0 for every J in J(B0);
3. ``cover``: an octree of [-R, R]^3 whose every leaf is outside S_c (lambda |z|^2 > c on it, with
   lambda the bound of step 1), inside B0, or passes V(H(Mz)) - (1 - gamma) V(Mz) < 0 and
   cos theta' > 0 by an interval jet (mean value form at its centre, intersected with the
   direct enclosure).

:func:`find_cover` searches the octree (split what fails, to a maximum depth);
:func:`check_cover` re-checks a stored one without searching: it rebuilds the leaves from the
split flags and evaluates every test again. Neither uses a solver.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cmas_leader.validated.interval import Interval, Jet, sqr
from cmas_leader.validated.sampled_loop import SampledLoop, sine_error_increment, sine_error_step

__all__ = ["LevelSet", "CoverResult", "positive_definite", "position_bound", "find_cover", "check_cover", "level_set"]

CHILD_OFFSETS = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)], dtype=float) * 2.0 - 1.0


@dataclass(frozen=True)
class LevelSet:
    """S_c in the coordinates z (module docstring): P, M (3, 3) floats, the level c, the decay
    gamma per period, the cube half-width R, the near-zero half-width b (R / 2^j)."""

    P: np.ndarray
    M: np.ndarray
    level: float
    decay: float
    half_width: float
    near_zero: float


def level_set(Q: np.ndarray, level: float, decay: float, near_zero_depth: int = 4) -> LevelSet:
    """The level set of V = s^T Q^-1 s at ``level``; R is sqrt(level) * 1.01 rounded up to a multiple
    of 1/128 (a short mantissa: every octree centre and half-width is then an exact float)."""
    P = np.linalg.inv(np.asarray(Q, dtype=float))
    P = 0.5 * (P + P.T)
    M = np.linalg.cholesky(np.asarray(Q, dtype=float))
    half_width = np.ceil(np.sqrt(level) * 1.01 * 128.0) / 128.0
    return LevelSet(P, M, float(level), float(decay), float(half_width), float(half_width / 2**near_zero_depth))


def _matmul(a: Any, b: Any) -> list[list[Any]]:
    """Product of two 3x3 matrices given as nested lists (or arrays) of generic entries."""
    return [[sum((a[i][k] * b[k][j] for k in range(3)), start=0.0 * a[i][0]) for j in range(3)] for i in range(3)]


def _entries(m: Interval) -> list[list[Interval]]:
    return [[m[..., i, j] for j in range(3)] for i in range(3)]


def positive_definite(m: list[list[Interval]]) -> np.ndarray:
    """Every symmetric matrix in the interval matrix is positive definite (Sylvester's criterion:
    the leading minors' interval enclosures are positive)."""
    minor_1 = m[0][0]
    minor_2 = m[0][0] * m[1][1] - m[0][1] * m[1][0]
    minor_3 = (
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    )
    return (minor_1.lo > 0) & (minor_2.lo > 0) & (minor_3.lo > 0)


def quadratic(P: np.ndarray, s: tuple[Any, Any, Any]) -> Any:
    """s^T P s, the squares as squares (tighter on intervals)."""
    out = P[0, 0] * sqr(s[0]) + P[1, 1] * sqr(s[1]) + P[2, 2] * sqr(s[2])
    return out + 2.0 * (P[0, 1] * (s[0] * s[1]) + P[0, 2] * (s[0] * s[2]) + P[1, 2] * (s[1] * s[2]))


def _from_z(M: np.ndarray, z: tuple[Any, Any, Any]) -> tuple[Any, Any, Any]:
    return tuple(M[i, 0] * z[0] + M[i, 1] * z[1] + M[i, 2] * z[2] for i in range(3))


def _form_in_z(level_set: LevelSet) -> list[list[Interval]]:
    """M^T P M, enclosed."""
    M, P = Interval(level_set.M), Interval(level_set.P)
    return _matmul(_entries(Interval(M.lo.T)), _matmul(_entries(P), _entries(M)))


def containment_bound(level_set: LevelSet) -> tuple[bool, float]:
    """(S_c lies in the cube, lambda with V(Mz) >= lambda |z|^2 proved): step 1."""
    form = _form_in_z(level_set)
    lam = level_set.level / level_set.half_width**2
    shifted = [[form[i][j] - (lam if i == j else 0.0) for j in range(3)] for i in range(3)]
    return bool(positive_definite(shifted)), lam


def position_bound(level_set: LevelSet) -> float | None:
    """kappa with e_x^2 + e_y^2 <= kappa V(s) for every s, proved (P - diag(1, 1, 0) / kappa > 0),
    or None: the largest position error on S_v is sqrt(kappa v)."""
    Q = np.linalg.inv(level_set.P)
    kappa = float(np.linalg.eigvalsh(0.5 * (Q[:2, :2] + Q[:2, :2].T)).max()) * (1.0 + 1e-9)
    P = _entries(Interval(level_set.P))
    inverse = Interval(1.0) / kappa
    shifted = [[P[i][j] - (inverse if i == j and i < 2 else 0.0) for j in range(3)] for i in range(3)]
    return kappa if bool(positive_definite(shifted)) else None


def near_zero_holds(loop: SampledLoop, level_set: LevelSet) -> bool:
    """Step 2 on B0 = [-b, b]^3."""
    b = level_set.near_zero
    box = Interval(np.full((1, 3), -b), np.full((1, 3), b))
    z = tuple(Jet.variables(box))
    nx, ny, ns, nc = sine_error_step(loop, *_from_z(level_set.M, z))  # type: ignore[arg-type]
    if not (nc.value.lo > 0).all():
        return False
    J = [[row.derivative[0, j] for j in range(3)] for row in (nx, ny, ns)]
    P = _entries(Interval(level_set.P))
    JT = [[J[j][i] for j in range(3)] for i in range(3)]
    JPJ = _matmul(JT, _matmul(P, J))
    form = _form_in_z(level_set)
    keep = 1.0 - level_set.decay
    return bool(np.all(positive_definite([[keep * form[i][j] - JPJ[i][j] for j in range(3)] for i in range(3)])))


def leaf_status(loop: SampledLoop, level_set: LevelSet, lam: float, centre: np.ndarray, r: float) -> np.ndarray:
    """Per leaf (centres (n, 3), half-width r): 0 fails, 1 outside S_c, 2 inside B0, 3 V decreases."""
    b = level_set.near_zero
    inner = np.all(np.abs(centre) + r <= b, axis=1)
    box = Interval(centre - r, centre + r)
    nearest = sqr(box[:, 0]) + sqr(box[:, 1]) + sqr(box[:, 2])
    outside = (nearest * lam).lo > level_set.level
    status = np.where(outside, 1, np.where(inner, 2, 0))
    todo = np.flatnonzero(status == 0)
    if len(todo):
        status[todo] = np.where(_decreases(loop, level_set, centre[todo], r), 3, 0)
    return status


def _decrease_margin(loop: SampledLoop, level_set: LevelSet, z: tuple[Any, Any, Any]) -> tuple[Any, Any]:
    """(V(H(Mz)) - (1 - gamma) V(Mz), cos theta') for generic z."""
    s = _from_z(level_set.M, z)
    d_x, d_y, d_s, heading = sine_error_increment(loop, *s)
    d = (d_x, d_y, d_s)
    P = level_set.P
    cross = sum((P[i, j] * (d[i] * s[j]) for i in range(3) for j in range(3)), start=0.0 * d_x)
    # V(s + d) - (1 - gamma) V(s) = V(d) + 2 d^T P s + gamma V(s): no difference of two V's
    return quadratic(P, d) + 2.0 * cross + level_set.decay * quadratic(P, s), heading


def _decreases(loop: SampledLoop, level_set: LevelSet, centre: np.ndarray, r: float) -> np.ndarray:
    box = Interval(centre - r, centre + r)
    margin, heading = _decrease_margin(loop, level_set, tuple(Jet.variables(box)))  # type: ignore[arg-type]
    at_centre, _ = _decrease_margin(loop, level_set, tuple(Interval(centre[:, k]) for k in range(3)))  # type: ignore[arg-type]
    spread = margin.derivative * Interval(np.full(centre.shape, -r), np.full(centre.shape, r))
    mean_value = at_centre + spread[:, 0] + spread[:, 1] + spread[:, 2]
    upper = np.minimum(mean_value.hi, margin.value.hi)
    return (upper < 0) & (heading.value.lo > 0)


@dataclass(frozen=True)
class CoverResult:
    """What the cover says: ``holds``; ``flags`` (hex of the split bits, breadth first); counts
    of leaves by status; the failing leaf (z centre, half-width) when it does not hold."""

    holds: bool
    flags: str
    leaves: dict[str, int]
    failure: tuple[list[float], float] | None = None
    reason: str = ""


def _pack(bits: list[bool]) -> str:
    return np.packbits(np.array(bits, dtype=np.uint8)).tobytes().hex() + f":{len(bits)}"


def _unpack(text: str) -> np.ndarray:
    hex_part, _, count = text.partition(":")
    return np.unpackbits(np.frombuffer(bytes.fromhex(hex_part), dtype=np.uint8))[: int(count)].astype(bool)


def _preconditions(loop: SampledLoop, level_set: LevelSet) -> tuple[float | None, str]:
    inside, lam = containment_bound(level_set)
    if not inside:
        return None, f"containment: S_c is not proved inside the cube of half-width {level_set.half_width}"
    if not near_zero_holds(loop, level_set):
        return None, f"near zero: (1 - gamma) M^T P M - J^T P J > 0 fails on B0 of half-width {level_set.near_zero}"
    return lam, ""


def find_cover(loop: SampledLoop, level_set: LevelSet, max_depth: int = 9) -> CoverResult:
    """Search the octree: split every leaf that fails, down to ``max_depth``."""
    lam, reason = _preconditions(loop, level_set)
    if lam is None:
        return CoverResult(False, "", {}, None, reason)
    centres, r, bits = np.zeros((1, 3)), level_set.half_width, []
    counts = {"outside": 0, "near zero": 0, "decrease": 0}
    for depth in range(max_depth + 1):
        status = leaf_status(loop, level_set, lam, centres, r)
        split = status == 0
        bits.extend(split.tolist())
        for name, code in (("outside", 1), ("near zero", 2), ("decrease", 3)):
            counts[name] += int((status == code).sum())
        if not split.any():
            return CoverResult(True, _pack(bits), counts)
        if depth == max_depth:
            bad = centres[split][0]
            why = f"V(H(s)) <= (1 - gamma) V(s) not proved on a leaf at the maximum depth {max_depth}"
            return CoverResult(False, "", counts, ((level_set.M @ bad).tolist(), r), why)
        centres = (centres[split][:, None, :] + 0.5 * r * CHILD_OFFSETS[None]).reshape(-1, 3)
        r *= 0.5
    raise AssertionError("unreachable")


def check_cover(loop: SampledLoop, level_set: LevelSet, flags: str) -> CoverResult:
    """Re-check a stored cover: rebuild its leaves from ``flags``, test every one again."""
    lam, reason = _preconditions(loop, level_set)
    if lam is None:
        return CoverResult(False, flags, {}, None, reason)
    try:
        bits = _unpack(flags)
    except ValueError:
        return CoverResult(False, flags, {}, None, "the cover's split flags are not readable")
    centres, r, used = np.zeros((1, 3)), level_set.half_width, 0
    counts = {"outside": 0, "near zero": 0, "decrease": 0}
    while len(centres):
        split = bits[used : used + len(centres)]
        if len(split) != len(centres):
            return CoverResult(False, flags, counts, None, "the cover's split flags end before its tree")
        used += len(centres)
        leaves = centres[~split]
        status = leaf_status(loop, level_set, lam, leaves, r) if len(leaves) else np.zeros(0, dtype=int)
        if (status == 0).any():
            bad = leaves[status == 0][0]
            return CoverResult(False, flags, counts, ((level_set.M @ bad).tolist(), r), "a stored leaf fails")
        for name, code in (("outside", 1), ("near zero", 2), ("decrease", 3)):
            counts[name] += int((status == code).sum())
        centres = (centres[split][:, None, :] + 0.5 * r * CHILD_OFFSETS[None]).reshape(-1, 3)
        r *= 0.5
    if used != len(bits):
        return CoverResult(False, flags, counts, None, "the cover's split flags go on after its tree")
    return CoverResult(True, flags, counts)
