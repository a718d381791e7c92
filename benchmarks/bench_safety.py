"""Benchmark (not a test): the safety filter's cost per call with 10 robots in range.

Scenes like a dense team's: a Burger (0.22 m/s, 2.84 rad/s, min_distance 0.3 m) with 10
neighbours 0.5-0.9 m away in random directions and headings (the margin is 0.45 m fresh), a static obstacle and an arena, a
nominal command that the neighbours mostly bend. Per call: :meth:`SafetyFilter.filter` (rows,
closed-form QP, the report), against clarabel solving the same QP (the rows built by the filter,
the solver set up and run: the baseline, measured in the same command). Both answers are compared.
The infeasible scenes (a barrier already violated) apart: the filter's least violation and the
command nearest nominal within it, against clarabel's LP then QP.
CPU time of this process, one BLAS thread; the median of ``--rounds`` rounds.

    .venv/bin/python benchmarks/bench_safety.py [--scenes 500] [--rounds 5]
"""

from __future__ import annotations

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import argparse
import statistics
import time

import clarabel
import numpy as np
from scipy import sparse

from cmas_common.actuators import ActuatorLimits
from cmas_common.safety import SafetyFilter

BURGER = ActuatorLimits(0.22, 2.84)


def scenes(count: int, neighbours: int, seed: int = 0, near: float = 0.5, far: float = 0.9):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        pose = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi)])
        angles = rng.uniform(0, 2 * np.pi, neighbours)
        ranges = rng.uniform(near, far, neighbours)
        positions = pose[:2] + np.column_stack([ranges * np.cos(angles), ranges * np.sin(angles)])
        out.append((pose, positions, rng.uniform(-np.pi, np.pi, neighbours), rng.uniform(0, 0.04, neighbours),
                    float(rng.uniform(0.1, 0.22)), float(rng.uniform(-1.0, 1.0))))  # fmt: skip
    return out


def clarabel_filter(f: SafetyFilter, scene, settings) -> np.ndarray:
    pose, positions, headings, ages, v, w = scene
    A, b, _ = f._rows(pose, positions, headings, ages, None, None, None)
    wv, ww = f.weights
    box = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
    G = np.vstack([box, A])
    h = np.concatenate([[0.22, 0.22, 2.84, 2.84], b])
    P = sparse.csc_matrix(np.diag([2 * wv * wv, 2 * ww * ww]))
    q = np.array([-2 * wv * wv * v, -2 * ww * ww * w])
    solver = clarabel.DefaultSolver(P, q, sparse.csc_matrix(G), h, [clarabel.NonnegativeConeT(len(h))], settings)
    return np.array(solver.solve().x)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--neighbours", type=int, default=10)
    args = parser.parse_args()
    f = SafetyFilter(BURGER, 0.3, obstacles=[(1.5, 1.5, 0.3)], arena=(-3, 3, -3, 3))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    drawn = scenes(args.scenes, args.neighbours)
    # the feasible scenes are timed here, the infeasible ones (the LP path) apart below
    cases = [c for c in drawn if not f.filter(c[0], c[4], c[5], c[1], c[2], c[3]).infeasible]
    ours_t, theirs_t = [], []
    for _ in range(args.rounds):
        start = time.process_time()
        ours = [f.filter(s[0], s[4], s[5], s[1], s[2], s[3]) for s in cases]
        ours_t.append((time.process_time() - start) / len(cases))
        start = time.process_time()
        theirs = [clarabel_filter(f, s, settings) for s in cases]
        theirs_t.append((time.process_time() - start) / len(cases))
    feasible = [(r, z) for r, z in zip(ours, theirs, strict=True) if not r.infeasible]
    gap = max(float(np.max(np.abs([r.v - z[0], r.omega - z[1]]))) for r, z in feasible)
    changed = sum(r.changed for r in ours) / len(ours)
    constraints = statistics.mean(r.constraints for r in ours)
    mine, base = statistics.median(ours_t), statistics.median(theirs_t)
    print(f"feasible scenes: {len(cases)} of {len(drawn)}, {args.neighbours} neighbours, changed {changed:.0%}, "
          f"rows that could bind {constraints:.1f} (+4 box), infeasible {len(ours) - len(feasible)}")  # fmt: skip
    print(f"safety filter (closed form): {mine * 1e6:7.1f} us per call (CPU)")
    print(f"clarabel, same QP:           {base * 1e6:7.1f} us per call (CPU)")
    print(f"ratio clarabel / closed form: {base / mine:.1f}x; largest difference {gap:.1e}")
    kept = {id(c) for c in cases}
    crowded = [c for c in drawn if id(c) not in kept] + scenes(20, args.neighbours, seed=1, near=0.3, far=0.5)
    crowded = [c for c in crowded if f.filter(c[0], c[4], c[5], c[1], c[2], c[3]).infeasible]
    ours_t, theirs_t = [], []
    for _ in range(args.rounds):
        start = time.process_time()
        results = [f.filter(s[0], s[4], s[5], s[1], s[2], s[3]) for s in crowded]
        ours_t.append((time.process_time() - start) / len(crowded))
        start = time.process_time()
        theirs = [clarabel_least_violation(f, s, settings) for s in crowded]
        theirs_t.append((time.process_time() - start) / len(crowded))
    slack_gap = max(abs(r.slack - t) for r, (t, _) in zip(results, theirs, strict=True))
    wv, ww = f.weights
    gap = max(
        float(np.max(np.abs([wv * (r.v - z[0]), ww * (r.omega - z[1])])))
        for r, (_, z) in zip(results, theirs, strict=True)
    )
    mine, base = statistics.median(ours_t), statistics.median(theirs_t)
    print(f"infeasible scenes (least violation, then nearest nominal): {len(crowded)}")
    print(f"safety filter (exact, in the plane): {mine * 1e6:7.1f} us per call (CPU)")
    print(f"clarabel, the LP then the QP:       {base * 1e6:7.1f} us per call (CPU)")
    print(
        f"ratio clarabel / exact: {base / mine:.1f}x; largest difference: slack {slack_gap:.1e}, command {gap:.1e} (W u)"
    )
    return 0


def clarabel_least_violation(f: SafetyFilter, scene, settings) -> tuple[float, np.ndarray]:
    """clarabel on the filter's infeasible path: the LP of least violation in z = W u, then the QP
    nearest nominal within that violation; (t*, u)."""
    pose, positions, headings, ages, v, w = scene
    A, b, _ = f._rows(pose, positions, headings, ages, None, None, None)
    W = np.array(f.weights)
    Az = A / W
    norms = np.linalg.norm(Az, axis=1)
    Az, bz = Az / norms[:, None], b / norms
    box = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
    box_b = np.array([0.22, 0.22, 2.84, 2.84]) * np.array([W[0], W[0], W[1], W[1]])
    G = np.vstack([np.column_stack([Az, -np.ones(len(Az))]), np.column_stack([box, np.zeros(4)]), [[0, 0, -1.0]]])
    h = np.concatenate([bz, box_b, [0.0]])
    cones = [clarabel.NonnegativeConeT(len(h))]
    lp = clarabel.DefaultSolver(
        sparse.csc_matrix((3, 3)), np.array([0, 0, 1.0]), sparse.csc_matrix(G), h, cones, settings
    )
    t = float(lp.solve().x[2])
    G = np.vstack([box, Az])
    h = np.concatenate([box_b, bz + t + 1e-9])
    P = sparse.csc_matrix(2.0 * np.eye(2))
    q = -2.0 * W * (v, w)
    qp = clarabel.DefaultSolver(P, q, sparse.csc_matrix(G), h, [clarabel.NonnegativeConeT(len(h))], settings)
    return t, np.array(qp.solve().x) / W


if __name__ == "__main__":
    raise SystemExit(main())
