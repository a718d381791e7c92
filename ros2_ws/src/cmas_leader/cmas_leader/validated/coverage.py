"""Whether a run is covered: certified level sets, the reach into them, and the settling they give.

A run (a start box, a horizon) is **covered** when the reach (:mod:`cmas_leader.validated.reach`)
proves every trajectory from the box inside a certified level set S_c
(:mod:`cmas_leader.validated.invariance`) within the horizon; from then on S_c holds it and V
falls by 1 - gamma_c per period, and by the decay of every smaller certified level once inside
it. The certified settling time is the first instant from which V's bound keeps the position
error within the radius asked: e_x^2 + e_y^2 <= kappa V (``position_bound``). Times are control
instants (k / control rate).

When a run is not covered, :func:`diagnose` says what the float simulation of sampled starts
shows: starts that do not enter within the horizon, or starts that enter after turning different
ways (unwrapped headings 2 pi apart). The latter is then proved with validated reaches of two
such starts: the heading at time T is continuous in the start, so some start between them ends at
theta = pi at every T, outside every S_c (cos theta < 0): no horizon covers that box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cmas_leader.convex_law import tracking_errors
from cmas_leader.tracking import ReferenceSample
from cmas_leader.validated.invariance import LevelSet, check_cover, find_cover, level_set, quadratic
from cmas_leader.validated.reach import ReachResult, reach, start_pieces
from cmas_leader.validated.sampled_loop import SampledLoop, pose_error_step

__all__ = ["certify_level", "settling_step", "RunCoverage", "cover_run", "diagnose", "pose_errors"]


def certify_level(
    loop: SampledLoop, Q: np.ndarray, level: float, decays: tuple[float, ...], depths: tuple[int, ...] = (4, 5, 6)
) -> tuple[LevelSet, str] | None:
    """The first (decay, near-zero depth) in that order whose cover of S_level holds: (level set,
    cover flags), or None."""
    for decay in decays:
        for depth in depths:
            ls = level_set(Q, level, decay, depth)
            with np.errstate(invalid="ignore", over="ignore"):
                found = find_cover(loop, ls)
            if found.holds:
                return ls, found.flags
    return None


def recheck_level(loop: SampledLoop, ls: LevelSet, flags: str) -> tuple[bool, str, dict[str, int]]:
    """(holds, reason, leaf counts) of a stored cover, re-checked without search."""
    with np.errstate(invalid="ignore", over="ignore"):
        result = check_cover(loop, ls, flags)
    return result.holds, result.reason, result.leaves


def settling_step(levels: list[tuple[float, float]], value: float, kappa: float, radius: float) -> int:
    """Periods after which V's bound, ``value`` now inside the largest certified level it fits,
    falling by the decay of the smallest certified level that holds it, brings the position
    error within ``radius`` (sqrt(kappa V) <= radius). ``levels``: (level, decay) pairs."""
    target = radius**2 / kappa
    ordered = sorted(levels)
    steps = 0
    while value > target:
        holding = [decay for level, decay in ordered if value <= level]
        if not holding or holding[0] <= 0:
            raise ValueError(f"V = {value:g} is in no certified level with a decay")
        decay = holding[0]
        inner = max([level for level, _ in ordered if level < value] + [target])
        # periods of this decay until the bound is at most the next threshold
        needed = max(1, math.ceil(math.log(inner / value) / math.log1p(-decay) - 1e-12))
        value *= (1.0 - decay) ** needed
        steps += needed
    return steps


@dataclass(frozen=True)
class RunCoverage:
    """One run's answer: ``covered``; per certified level the entry period (None: not proved) and
    V's bound there; the settling period (None unless covered); why not, when not."""

    covered: bool
    entry: dict[float, int | None]
    entry_value: dict[float, float]
    settling: int | None
    reason: str
    pieces_max: int


def cover_run(
    loop: SampledLoop,
    levels: list[LevelSet],
    kappa: float,
    start: np.ndarray,
    half_widths: np.ndarray,
    reference_pose: np.ndarray,
    horizon_steps: int,
    radius: float = 0.05,
    max_pieces: int = 4000,
) -> RunCoverage:
    """Reach every certified level from the start box; the settling from the best entry."""
    pairs = [(ls.level, ls.decay) for ls in levels]
    ordered = sorted(levels, key=lambda s: s.level)
    inner, outer = ordered[0], tuple(ls.level for ls in ordered[1:])
    pieces = start_pieces(reference_pose, start - half_widths, start + half_widths, 1)
    result: ReachResult = reach(loop, pieces, inner.P, inner.level, horizon_steps, max_pieces=max_pieces, outer=outer)
    entry: dict[float, int | None] = {}
    values: dict[float, float] = {}
    candidates = []
    if result.covered:
        k, v = int(result.entry_step.max()), float(result.entry_value.max())
        entry[inner.level], values[inner.level] = k, v
        candidates.append(k + settling_step(pairs, v, kappa, radius))
    else:
        entry[inner.level] = None
    outer_entry = [int(k) for k in result.outer_entry]
    if not result.covered and outer and outer_entry[-1] < 0:
        # the pieces kept for the inner level outgrew the budget: reach the outermost alone
        alone = reach(loop, pieces, inner.P, outer[-1], horizon_steps, max_pieces=max_pieces)
        most = max(result.pieces_max, alone.pieces_max)
        outer_entry[-1] = int(alone.entry_step.max()) if alone.covered else -1
        result = ReachResult(False, result.entry_step, result.entry_value, result.entry_heading, most, alone.reason)
    for level, k in zip(outer, outer_entry):
        entry[level] = k if k >= 0 else None
        if k >= 0:  # every trajectory in S_level from period k on: V <= level there
            values[level] = level
            candidates.append(k + settling_step(pairs, level, kappa, radius))
    covered = bool(candidates)
    reason = "" if covered else f"S_{max(ls.level for ls in levels):g}: {result.reason}"
    return RunCoverage(covered, entry, values, min(candidates) if covered else None, reason, result.pieces_max)


def pose_errors(reference_pose: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(e_x, e_y, theta) of eq. (13) for poses (n, 3) against one reference pose, theta unwrapped
    (phi_r - phi): the controller's ``tracking_errors`` with the heading error kept as an angle."""
    x_r, y_r, phi_r = (float(v) for v in reference_pose)
    errors = tracking_errors(poses, ReferenceSample(x_r, y_r, phi_r, 0.0, 0.0))
    return np.column_stack((errors[:, 0], errors[:, 1], phi_r - poses[:, 2]))


def _sample_starts(start: np.ndarray, half_widths: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    corners = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)], dtype=float) * 2 - 1
    unit = np.vstack([np.zeros((1, 3)), corners, np.random.default_rng(seed).uniform(-1, 1, (n, 3))])
    return start + unit * half_widths


def diagnose(
    loop: SampledLoop,
    ls: LevelSet,
    start: np.ndarray,
    half_widths: np.ndarray,
    reference_pose: np.ndarray,
    horizon_steps: int,
    samples: int = 2000,
) -> str:
    """What the float simulation of sampled starts of the box says about S_c within the horizon
    (module docstring); a two-way turn is proved by validated reaches of two starts."""
    poses = _sample_starts(start, half_widths, samples)
    x, y, t = pose_errors(reference_pose, poses).T
    entered = np.full(len(poses), -1)
    winding = np.zeros(len(poses), dtype=int)
    for k in range(horizon_steps + 1):
        inside = (quadratic(ls.P, (x, y, np.sin(t))) <= ls.level) & (np.cos(t) > 0) & (entered < 0)
        entered[inside], winding[inside] = k, np.round(t[inside] / (2 * np.pi)).astype(int)
        if (entered >= 0).all():
            break
        x, y, t = pose_error_step(loop, x, y, t)
    never = np.flatnonzero(entered < 0)
    if len(never):
        p = poses[never[0]]
        return (
            f"the simulation from the start ({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}) of the box does not enter "
            f"S_{ls.level:g} within the horizon ({len(never)} of {len(poses)} sampled starts do not)"
        )
    if len(set(winding.tolist())) > 1:
        return _two_way_turn(loop, ls, poses, winding, reference_pose, horizon_steps)
    return "every sampled start enters in simulation: the enclosure is too wide to prove it (split the box)"


def _two_way_turn(loop, ls, poses, winding, reference_pose, horizon_steps) -> str:
    a, b = poses[winding == winding.min()][0], poses[winding == winding.max()][0]
    proved: list[int | None] = []
    for p in (a, b):
        result = reach(loop, start_pieces(reference_pose, p, p, 1), ls.P, ls.level, horizon_steps)
        if not result.covered:
            proved.append(None)
            continue
        low, high = (result.entry_heading[0] + np.pi / 2) / (2 * np.pi)
        proved.append(int(np.floor(low)) if np.floor(low) == np.floor(high) else None)
    text = (
        f"the box holds starts that turn different ways: ({a[0]:.4f}, {a[1]:.4f}, {a[2]:.4f}) enters with "
        f"theta near {2 * np.pi * winding.min():.2f}, ({b[0]:.4f}, {b[1]:.4f}, {b[2]:.4f}) near "
        f"{2 * np.pi * winding.max():.2f} (simulated)"
    )
    if None not in proved and proved[0] != proved[1]:
        text += (
            "; proved by validated reaches of both, so by continuity some start between them faces "
            "backwards (theta = pi, outside every level set) at every time: no horizon covers this box"
        )
    return text
