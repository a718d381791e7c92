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
from cmas_leader.synthesis.verify import (
    VerificationReport,
    certified_decay_rate,
    verify_bounded,
    verify_certificate,
    verify_theorem1,
)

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
        return theorem1_blocks(A, B, params, c, slack=SPEC_SLACK)

    m = params.margin
    return unknowns, lmis, {"Psi": (-1, m), "lyapunov": (1, m), "P": (1, m), "energy": (1, 0.0)}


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
        if params.decay_rate > 0 or params.effort is not None:  # the performance asked may be what fails
            advice = (
                "the performance asked (decay_rate, effort) may be what cannot be met: lower decay_rate, "
                "raise effort.energy, or set maximize: decay_rate to find the largest rate that fits",
            )
            return Infeasible(config, f"{run.name} reports {run.status}", run, advice=advice)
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


def best_decay_rate(config: SynthesisConfig, max_solves: int = 12) -> float | None:
    """Largest certified decay rate with the other specs of ``config`` (for the advice of an
    infeasible bounded design): :func:`maximize_decay_rate` from zero; None when not even a
    rate of MIN_RATE fits."""
    outcome = maximize_decay_rate(with_decay_rate(config, 0.0), max_solves=max_solves, advise=False)
    return certified_rate_of(outcome) if isinstance(outcome, Certified) else None


def synthesize_bounded(
    config: SynthesisConfig, progress: Progress | None = None, *, advise: bool = True
) -> SynthesisOutcome:
    """The bounded PDC design; infeasible, with ``advise`` the largest feasible decay rate is
    searched for the advice (up to 12 more solves, each verified)."""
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
    if (run.z is None or is_infeasible_status(run.status)) and not advise:
        return Infeasible(config, f"{run.name} reports {run.status}", run)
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


def _solve_as_given(config: SynthesisConfig, progress: Progress | None = None, advise: bool = True) -> SynthesisOutcome:
    if config.formulation == "bounded":
        return synthesize_bounded(config, progress, advise=advise)
    return synthesize_theorem1(config, progress)


def synthesize(config: SynthesisConfig, progress: Progress | None = None) -> SynthesisOutcome:
    """Solve the config's formulation; every answer is re-checked with numpy. With
    ``maximize: decay_rate`` the answer is the design of the largest decay rate certified
    (:func:`maximize_decay_rate`)."""
    if config.maximize == "decay_rate":
        return maximize_decay_rate(config, progress=progress)
    return _solve_as_given(config, progress)


def with_decay_rate(config: SynthesisConfig, rate: float) -> SynthesisConfig:
    """``config`` asking for the decay rate ``rate``, solved as given (no maximization)."""
    return replace(config, parameters=replace(config.parameters, decay_rate=float(rate)), maximize=None)


#: the bisection of :func:`maximize_decay_rate` stops when its bracket is this narrow, relative
RATE_TOLERANCE = 0.02
MIN_RATE = 1e-6  # 1/s: the bounded design needs a positive rate; below this a design counts as not decaying


def maximize_decay_rate(
    config: SynthesisConfig,
    *,
    start: Certified | None = None,
    tolerance: float = RATE_TOLERANCE,
    max_solves: int = 30,
    progress: Progress | None = None,
    advise: bool = True,
) -> SynthesisOutcome:
    """The certified design of the largest decay rate alpha the config's other specifications
    allow, found by bisection: every trial is a full solve and numpy re-check, and the answer is
    the verified design of the largest alpha that passed (its rate is what it certifies, which is
    at least the alpha asked).

    The search starts at the config's decay rate (or ``start``'s certified rate, a design known to
    fit: for a family swept along a relaxing parameter, the previous member), doubles it until a
    solve fails, then halves the bracket until it is ``tolerance`` of its lower end narrow. The
    search assumes feasibility is monotone in alpha, which holds for the LMIs (alpha enters as
    2 alpha P_i or 2 alpha Q with P_i, Q > 0, so a certificate for alpha is one for any smaller
    alpha) but not always for a solver's answers; every answer is re-checked, so a solver's
    failure can only make the answer lower, never wrong. If no trial passes, or the best one
    certifies less than ``start``, ``start``'s certificate is re-checked against this config (it
    holds whenever this config only relaxes ``start``'s) and returned when it verifies.
    """
    params = config.parameters
    floor = MIN_RATE if config.formulation == "bounded" else 0.0
    solves = 0

    def attempt(rate: float) -> Certified | None:
        nonlocal solves
        solves += 1
        outcome = _solve_as_given(with_decay_rate(config, rate), advise=False)
        if progress:
            verdict = "certified" if isinstance(outcome, Certified) else "no certificate"
            progress(f"synth: decay rate {rate:.5g} 1/s: {verdict}")
        return outcome if isinstance(outcome, Certified) else None

    best: Certified | None = None
    lo = max(floor, float(params.decay_rate))
    if start is not None:
        lo = max(lo, certified_rate_of(start) or 0.0)
    best = attempt(lo)
    if best is None and lo > floor:
        lo = floor
        best = attempt(lo)
    if best is None:
        fallback = _recheck(start, config) if start is not None else None
        if fallback is not None:
            return fallback
        return _solve_as_given(with_decay_rate(config, lo), progress, advise)  # the Infeasible, with its diagnosis
    lo = max(lo, certified_rate_of(best) or lo)
    hi: float | None = None
    while solves < max_solves:
        if hi is None:  # doubling until a trial fails
            rate = max(2.0 * lo, 0.05)
        elif hi - lo > tolerance * max(lo, 1e-3):  # then halving the bracket
            rate = 0.5 * (lo + hi)
        else:
            break
        trial = attempt(rate)
        if trial is None:
            hi = rate
        else:
            best, lo = trial, max(rate, certified_rate_of(trial) or rate)
    assert best is not None
    if start is not None and (certified_rate_of(best) or 0.0) < (certified_rate_of(start) or 0.0):
        # the solver can fail at rates the relaxed problem admits (at start's own tight rate, say)
        # and the bisection then ends below start's rate: start's certificate still holds here
        kept = _recheck(start, config)
        if kept is not None:
            best = kept
    rate = certified_rate_of(best) or 0.0
    bound = (
        f"the solver found none when asked {hi:.5g} 1/s"
        if hi is not None
        else f"stopped after {solves} solves, none failed"
    )
    note = f"decay rate maximized by bisection ({solves} solves): {rate:.5g} 1/s certified; {bound}"
    report = replace(best.verification, notes=best.verification.notes + (note,))
    return replace(best, config=replace(best.config, maximize="decay_rate"), verification=report)


def certified_rate_of(outcome: Certified) -> float | None:
    """The decay rate (1/s) the outcome's numpy re-check proves."""
    return certified_decay_rate(outcome.verification)


def _recheck(previous: Certified, config: SynthesisConfig) -> Certified | None:
    """``previous``'s gains and certificate, re-verified against ``config`` at ``previous``'s rate."""
    target = with_decay_rate(config, float(previous.config.parameters.decay_rate))  # the rate it was solved for
    report = verify_certificate(target.formulation, target.space, target.parameters, previous.F, previous.certificate)
    if not report.passed:
        return None
    return Certified(replace(target, maximize="decay_rate"), previous.F, previous.certificate, previous.solver, report)


#: the parameters a family may be swept along: they bound the effort, so a larger value relaxes
#: the design (every certificate for a value holds for any larger one)
SWEEPABLE = {
    "bounded": ("feedback_bounds.v_b", "feedback_bounds.omega_b", "feedback_bounds.scale"),
    "repaired": ("effort.energy",),
}


def with_parameter(config: SynthesisConfig, key: str, value: float) -> SynthesisConfig:
    """``config`` with the swept parameter ``key`` (one of SWEEPABLE) set to ``value``
    (``feedback_bounds.scale`` multiplies both feedback bounds)."""
    params = config.parameters
    if key not in SWEEPABLE.get(config.formulation, ()):
        known = ", ".join(SWEEPABLE.get(config.formulation, ())) or "none"
        raise ValueError(f"--sweep: {config.formulation} designs sweep {known}, not {key!r}")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"--sweep: {key} values must be positive numbers, got {value!r}")
    if isinstance(params, BoundedParameters):
        bounds = params.feedback_bounds.copy()
        if key == "feedback_bounds.scale":
            bounds = bounds * value
        else:
            bounds[0 if key.endswith("v_b") else 1] = value
        return replace(config, parameters=replace(params, feedback_bounds=bounds))
    if params.effort is None:
        raise ValueError("--sweep effort.energy: the config has no effort section to sweep")
    return replace(config, parameters=replace(params, effort=replace(params.effort, energy=float(value))))


def synthesize_family(
    config: SynthesisConfig, key: str, values: list[float], progress: Progress | None = None
) -> list[tuple[float, SynthesisOutcome]]:
    """One design per value of the effort parameter ``key``, in ascending order, each of the
    largest certified decay rate (:func:`maximize_decay_rate`), each search starting from the
    previous member: a larger effort budget relaxes the LMIs, so the certified rate never drops
    along the family (the previous certificate is re-verified and kept if the solver finds none
    better)."""
    family: list[tuple[float, SynthesisOutcome]] = []
    previous: Certified | None = None
    for value in sorted(values):
        member = with_parameter(config, key, value)
        if progress:
            progress(f"synth: family member {key} = {value:g}")
        outcome = maximize_decay_rate(member, start=previous, progress=progress)
        if isinstance(outcome, Certified):
            previous = outcome
        family.append((value, outcome))
    return family


def theorem1_with_fixed_gains(config: SynthesisConfig, F: np.ndarray) -> SolverRun:
    """Theorem 1 with F_i given (S_i = I F_i): is there any certificate for these gains?"""
    unknowns, lmis, senses = _theorem1_problem(config, F_fixed=F)
    return solve_lmis(unknowns, lmis, senses, config.solver)
