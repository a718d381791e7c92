"""Posing the LMIs to CVXPY (Clarabel or SCS), solving, and re-checking every answer with numpy.

The one module of the leader that imports CVXPY; gain files and the leader node never load it.
"""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import cvxpy as cp
import numpy as np

from cmas_leader.qlpv import vertex_matrices
from cmas_leader.synthesis.config import (
    SOLVERS,
    BoundedParameters,
    SynthesisConfig,
    TheoremOneParameters,
    bounded_subspace,
)
from cmas_leader.synthesis.diagnose import Theorem1Diagnosis, diagnose_theorem1
from cmas_leader.synthesis.lmis import (
    LmiFunction,
    Unknowns,
    _t,
    affine_maps,
    pdc_blocks,
    pdc_unknowns,
    theorem1_blocks,
    theorem1_unknowns,
)
from cmas_leader.synthesis.verify import VerificationReport, verify_bounded, verify_theorem1

#: the bounded design asks the solver for this much more than the specification, so that the
#: numpy re-check of the exact specification has room for the solver's tolerance
SPEC_SLACK = 1e-3

Progress = Callable[[str], None]


def _cvxpy_constraints(z, maps, senses: Mapping[str, tuple[int, float]]):
    """PSD constraints sense * (blocks) >= margin * I for every block of every family."""
    constraints = []
    for name, (C, c0, shape) in maps.items():
        sense, margin = senses[name]
        m, k, _ = shape
        flat = C @ z + c0
        eye = margin * np.eye(k)
        for b in range(m):
            block = cp.reshape(flat[b * k * k : (b + 1) * k * k], (k, k), order="C")
            constraints.append(sense * block >> eye)
    return constraints


@dataclass(frozen=True)
class SolverRun:
    name: str
    status: str
    solve_time: float  # the solver's own time
    wall_time: float  # build + CVXPY compile + solve
    z: np.ndarray | None

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "status": self.status,
            "solve_time_s": self.solve_time,
            "wall_time_s": self.wall_time,
        }


class _Ticker:
    """Reports elapsed time through ``progress`` every ``every`` seconds while a solve runs."""

    def __init__(self, progress: Progress | None, label: str, every: float = 5.0):
        self.progress, self.label, self.every = progress, label, every
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self):
        progress = self.progress
        if progress is not None:
            start = time.perf_counter()

            def run():
                while not self._stop.wait(self.every):
                    progress(f"{self.label} ... {time.perf_counter() - start:.0f} s")

            self._thread = threading.Thread(target=run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def solve_lmis(
    unknowns: Unknowns,
    lmis: LmiFunction,
    senses: Mapping[str, tuple[int, float]],
    solver: str,
    progress: Progress | None = None,
    label: str = "",
) -> SolverRun:
    """Pose ``sense * blocks >= margin I`` for every family (a feasibility problem) and solve."""
    start = time.perf_counter()
    maps = affine_maps(unknowns, lmis)
    z = cp.Variable(unknowns.size)
    problem = cp.Problem(cp.Minimize(0), _cvxpy_constraints(z, maps, senses))
    n_lmis = sum(shape[0] for _, _, shape in maps.values())
    cvx_solver = SOLVERS[solver]
    if progress:
        progress(f"synth: {label}{n_lmis} LMIs in {unknowns.size} unknowns; solving with {cvx_solver} ...")
    with _Ticker(progress, f"synth: still solving with {cvx_solver}"):
        try:
            with warnings.catch_warnings():
                # an inaccurate status is reported as such and the answer is re-checked anyway
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                problem.solve(solver=cvx_solver)
        except cp.error.SolverError as exc:
            return SolverRun(cvx_solver, f"solver_error: {exc}", float("nan"), time.perf_counter() - start, None)
    wall = time.perf_counter() - start
    stats = problem.solver_stats
    solve_time = float(stats.solve_time) if stats and stats.solve_time is not None else wall
    value = None if z.value is None else np.array(z.value)
    if progress:
        progress(f"synth: {cvx_solver} {problem.status} (solver {solve_time:.2f} s, total {wall:.2f} s)")
    return SolverRun(cvx_solver, str(problem.status), solve_time, wall, value)


def is_infeasible_status(status: str) -> bool:
    return status.startswith("infeasible")


@dataclass(frozen=True)
class Certified:
    """A solved and numpy-verified design."""

    config: SynthesisConfig
    F: np.ndarray  # (l, 2, 3) in vertex order
    certificate: dict[str, np.ndarray]
    solver: SolverRun
    verification: VerificationReport


@dataclass(frozen=True)
class Infeasible:
    """No certificate: the solver found none, or its answer failed the numpy re-check."""

    config: SynthesisConfig
    reason: str
    solver: SolverRun
    diagnosis: Theorem1Diagnosis | None = None
    verification: VerificationReport | None = None
    advice: tuple[str, ...] = field(default_factory=tuple)

    def render(self) -> str:
        parts = [f"no certificate ({self.config.formulation}): {self.reason}"]
        if self.verification is not None:
            parts.append(self.verification.render())
        if self.diagnosis is not None:
            parts.append(self.diagnosis.render())
        parts += list(self.advice)
        return "\n".join(parts)


SynthesisOutcome = Certified | Infeasible


def _theorem1_problem(config: SynthesisConfig, F_fixed: np.ndarray | None = None):
    params = config.parameters
    assert isinstance(params, TheoremOneParameters), config.formulation
    A, B = vertex_matrices(config.space, config.vertex_model)
    unknowns = theorem1_unknowns(config.space.n_vertices, with_S=F_fixed is None)

    def lmis(c):
        if F_fixed is not None:
            c = dict(c, S=c["I"] @ F_fixed)
        return theorem1_blocks(A, B, params, c)

    m = params.margin
    return unknowns, lmis, {"Psi": (-1, m), "lyapunov": (1, m), "P": (1, m)}


def synthesize_theorem1(config: SynthesisConfig, progress: Progress | None = None) -> SynthesisOutcome:
    params = config.parameters
    assert isinstance(params, TheoremOneParameters), config.formulation
    unknowns, lmis, senses = _theorem1_problem(config)
    run = solve_lmis(
        unknowns,
        lmis,
        senses,
        config.solver,
        progress,
        label=f"Theorem 1 ({config.formulation}, {config.space.n_vertices} vertices): ",
    )
    if run.z is None or is_infeasible_status(run.status):
        diagnosis = diagnose_theorem1(config.space, config.vertex_model, params, run.status)
        return Infeasible(config, f"{run.name} reports {run.status}", run, diagnosis)
    cert = unknowns.unpack(run.z)
    F = np.linalg.solve(cert["I"], cert["S"])
    report = verify_theorem1(config.space, config.vertex_model, params, F, cert)
    if not report.passed:
        diagnosis = diagnose_theorem1(config.space, config.vertex_model, params, run.status)
        return Infeasible(
            config,
            f"{run.name} returned '{run.status}' but its answer fails the numpy re-check",
            run,
            diagnosis,
            report,
        )
    return Certified(config, F, cert, run, report)


def _bounded_problem(config: SynthesisConfig, params: BoundedParameters):
    sub, _ = bounded_subspace(config.space)
    A, B = vertex_matrices(sub, "small_error")
    unknowns = pdc_unknowns(sub.n_vertices)

    def lmis(c):
        return pdc_blocks(A, B, params, c, slack=SPEC_SLACK)

    senses = {"decay": (-1, 0.0), "input": (1, 0.0), "containment": (1, 0.0), "Q": (1, 0.0)}
    return unknowns, lmis, senses


def best_decay_rate(config: SynthesisConfig, iterations: int = 8) -> float | None:
    """Largest feasible decay rate (bisection, Clarabel) with the other specs of ``config``."""
    params = config.parameters
    assert isinstance(params, BoundedParameters), config.formulation

    def feasible(rate: float) -> bool:
        trial = replace(params, decay_rate=rate)
        unknowns, lmis, senses = _bounded_problem(replace(config, parameters=trial), trial)
        run = solve_lmis(unknowns, lmis, senses, "clarabel")
        return run.z is not None and run.status.startswith("optimal")

    lo, hi = 0.0, params.decay_rate
    if not feasible(1e-6):
        return None
    lo = 1e-6
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    return lo


def synthesize_bounded(config: SynthesisConfig, progress: Progress | None = None) -> SynthesisOutcome:
    params = config.parameters
    assert isinstance(params, BoundedParameters), config.formulation
    sub, to_sub = bounded_subspace(config.space)
    unknowns, lmis, senses = _bounded_problem(config, params)
    run = solve_lmis(
        unknowns,
        lmis,
        senses,
        config.solver,
        progress,
        label=f"bounded PDC on the {sub.n_vertices} vertices of ({', '.join(sub.names)}): ",
    )
    if run.z is None or is_infeasible_status(run.status):
        if progress:
            progress("synth: searching the largest feasible decay rate ...")
        best = best_decay_rate(config)
        if best is None:
            advice = (
                "not even plain stability fits: enlarge feedback_bounds, shrink "
                "initial_error, or narrow the omega_r interval to the trajectory's range "
                "(errata: the e_c = lower-bound vertex binds)",
            )
        else:
            advice = (
                f"decay_rate {params.decay_rate:g} is too fast for these bounds: the "
                f"largest feasible is about {best:.3g} 1/s. Lower decay_rate, shrink "
                f"initial_error, or narrow the omega_r interval.",
            )
        return Infeasible(config, f"{run.name} reports {run.status}", run, advice=advice)
    cert = unknowns.unpack(run.z)
    F_sub = np.linalg.solve(cert["Q"].T, _t(cert["Y"])).swapaxes(-1, -2)  # Y Q^-1
    F = F_sub[to_sub]
    report = verify_bounded(config.space, params, F, cert)
    if not report.passed:
        return Infeasible(
            config,
            f"{run.name} returned '{run.status}' but its answer fails the numpy re-check",
            run,
            verification=report,
        )
    return Certified(config, F, cert, run, report)


def synthesize(config: SynthesisConfig, progress: Progress | None = None) -> SynthesisOutcome:
    """Solve the config's formulation; every answer is re-checked with numpy."""
    if config.formulation == "bounded":
        return synthesize_bounded(config, progress)
    return synthesize_theorem1(config, progress)


def theorem1_with_fixed_gains(config: SynthesisConfig, F: np.ndarray) -> SolverRun:
    """Theorem 1 with F_i given (S_i = I F_i): is there any certificate for these gains?"""
    unknowns, lmis, senses = _theorem1_problem(config, F_fixed=F)
    return solve_lmis(unknowns, lmis, senses, config.solver)
