"""The numpy re-check of a certificate, after every solve and from any gain file."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from cmas_leader.qlpv import SchedulingSpace, vertex_matrices
from cmas_leader.synthesis.config import (
    VERTEX_MODEL,
    BoundedParameters,
    TheoremOneParameters,
    bounded_subspace,
)
from cmas_leader.synthesis.lmis import (
    _t,
    corner_levels,
    initial_error_corners,
    pdc_blocks,
    pdc_pairs,
    theorem1_blocks,
    theorem1_decay_part,
)


@dataclass(frozen=True)
class Check:
    """One numpy check: ``values`` per block, each required to satisfy ``requirement``."""

    name: str
    requirement: str  # "< 0", "> 0", "<= x", ">= x", "== 0"
    values: tuple[float, ...]
    passed: tuple[bool, ...]
    labels: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return all(self.passed)

    @property
    def worst(self) -> float:
        v = np.array(self.values)
        if self.requirement.startswith(("<", "==")):
            return float(v.max())
        return float(v.min())

    def summary(self) -> str:
        n_fail = len(self.passed) - sum(self.passed)
        verdict = "pass" if self.ok else f"FAIL at {n_fail} of {len(self.passed)}"
        return f"{self.name}: worst {self.worst:.6g} (need {self.requirement}) -> {verdict}"

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            "requirement": self.requirement,
            "worst": self.worst,
            "passed": self.ok,
            "values": list(self.values),
            "value_passed": list(self.passed),
        }
        if self.labels:
            d["labels"] = list(self.labels)
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> Check:
        return cls(
            d["name"],
            d["requirement"],
            tuple(d["values"]),
            tuple(bool(p) for p in d["value_passed"]),
            tuple(d.get("labels", ())),
        )


@dataclass(frozen=True)
class VerificationReport:
    """The outcome of re-checking a certificate with numpy."""

    certified: bool
    checks: tuple[Check, ...]
    notes: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        return self.certified and all(c.ok for c in self.checks)

    def render(self) -> str:
        head = "certificate verified" if self.passed else "NOT a valid certificate"
        lines = [head] + [f"  {c.summary()}" for c in self.checks]
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "certified": self.certified,
            "passed": self.passed,
            "checks": [c.to_dict() for c in self.checks],
            "notes": list(self.notes),
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> VerificationReport:
        return cls(bool(d["certified"]), tuple(Check.from_dict(c) for c in d["checks"]), tuple(d.get("notes", ())))


def _tolerance(blocks: np.ndarray) -> np.ndarray:
    """What an eigenvalue must clear to be a sign and not rounding: 100 n eps ||block||_2."""
    k = blocks.shape[-1]
    return 100.0 * k * np.finfo(float).eps * np.linalg.norm(blocks, ord=2, axis=(-2, -1))


def definiteness_check(name: str, blocks: np.ndarray, sense: int, labels: Sequence[str] = ()) -> Check:
    """Largest (sense -1) or smallest (sense +1) eigenvalue of every block, with its sign."""
    sym = 0.5 * (blocks + _t(blocks))
    eig = np.linalg.eigvalsh(sym)
    tol = _tolerance(sym)
    if sense < 0:
        values = eig[:, -1]
        passed = values < -tol
        req = "< 0"
    else:
        values = eig[:, 0]
        passed = values > tol
        req = "> 0"
    return Check(name, req, tuple(values.tolist()), tuple(passed.tolist()), tuple(labels))


def bound_check(name: str, values: np.ndarray, limit: float, upper: bool = True, labels: Sequence[str] = ()) -> Check:
    values = np.asarray(values, dtype=float).ravel()
    passed = values <= limit if upper else values >= limit
    return Check(
        name, f"{'<=' if upper else '>='} {limit:.6g}", tuple(values.tolist()), tuple(passed.tolist()), tuple(labels)
    )


def negative_check(name: str, values: np.ndarray, labels: Sequence[str] = ()) -> Check:
    values = np.asarray(values, dtype=float).ravel()
    return Check(name, "< 0", tuple(values.tolist()), tuple((values < 0).tolist()), tuple(labels))


def _relative_mismatch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-block ||a - b|| / max(||a||, ||b||, tiny)."""
    axes = tuple(range(1, a.ndim))
    diff = np.sqrt(((a - b) ** 2).sum(axis=axes))
    scale = np.maximum(np.sqrt((a**2).sum(axis=axes)), np.sqrt((b**2).sum(axis=axes)))
    return diff / np.maximum(scale, 1e-300)


CONSISTENCY_TOL = 1e-8
#: the name every certified-decay-rate check starts with (``certified_decay_rate`` reads it)
RATE_CHECK = "decay rate certified by each"


def certified_decay_rate(report: VerificationReport) -> float | None:
    """The decay rate alpha (1/s) a verified report proves (dV/dt <= -2 alpha V): the smallest over
    its blocks; None if the report has no such check or does not pass."""
    for check in report.checks:
        if check.name.startswith(RATE_CHECK):
            return check.worst if report.passed else None
    return None


def theorem1_certified_rates(psi0: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Per vertex, the largest alpha with Psi_i(0) + alpha d Psi_i/d alpha < 0 (NaN where Psi_i(0)
    is not < 0): 1 / lambda_max(L^-1 M L^-T) with -Psi_i(0) = L L^T, M = d Psi_i / d alpha >= 0."""
    M = theorem1_decay_part(P)
    rates = np.full(len(psi0), np.nan)
    for i, (block, m) in enumerate(zip(psi0, M)):
        try:
            L = np.linalg.cholesky(-0.5 * (block + block.T))
        except np.linalg.LinAlgError:
            continue
        Li = np.linalg.inv(L)
        top = np.linalg.eigvalsh(Li @ (0.5 * (m + m.T)) @ Li.T)[-1]
        rates[i] = np.inf if top <= 0 else 1.0 / top
    return rates


def verify_theorem1(
    space: SchedulingSpace,
    vertex_model: str,
    params: TheoremOneParameters,
    F: np.ndarray,
    certificate: Mapping[str, np.ndarray],
) -> VerificationReport:
    """Re-check Theorem 1 for the gains F actually used: Psi_i built with S_i = I F_i."""
    A, B = vertex_matrices(space, vertex_model)
    labels = [str(i) for i in range(space.n_vertices)]
    I = certificate["I"]
    c = dict(certificate)
    c["S"] = I @ F
    blocks = theorem1_blocks(A, B, params, c)
    rates = theorem1_certified_rates(theorem1_blocks(A, B, params, c, decay_rate=0.0)["Psi"], c["P"])
    checks = [
        definiteness_check("Psi_i (24), largest eigenvalue", blocks["Psi"], -1, labels),
        definiteness_check("P_i, smallest eigenvalue", blocks["P"], +1, labels),
        definiteness_check("(23) block P_d - sum P_i/l + X/l, smallest eigenvalue", blocks["lyapunov"], +1, labels),
        bound_check(
            "S_i = I F_i (relative mismatch of the stored S_i)",
            _relative_mismatch(certificate["S"], c["S"]),
            CONSISTENCY_TOL,
            labels=labels,
        ),
        bound_check(
            "symmetry of X and P_i (relative asymmetry)",
            _relative_mismatch(
                np.concatenate([certificate["X"][None], certificate["P"]]),
                _t(np.concatenate([certificate["X"][None], certificate["P"]])),
            ),
            CONSISTENCY_TOL,
        ),
        bound_check("condition number of I (F_i = I^-1 S_i)", np.array([np.linalg.cond(I)]), 1e12),
        negative_check(
            "frozen vertex closed loops A_i - B_i F_i, max Re eig (implied by Psi_i < 0)",
            np.linalg.eigvals(A - B @ F).real.max(axis=1),
            labels,
        ),
        bound_check(
            f"{RATE_CHECK} Psi_i (largest alpha with Psi_i + 2 alpha diag(P_i, 0, 0) < 0)",
            rates,
            params.decay_rate,
            upper=False,
            labels=labels,
        ),
    ]
    if params.effort is not None:
        levels = corner_levels(certificate["P"], params.effort.initial_error).max(axis=1)
        checks.append(
            bound_check(
                "energy bound: max over the initial-error corners of e^T P_i e (>= the integral of |u_b|^2)",
                levels,
                params.effort.energy,
                labels=labels,
            )
        )
    notes: tuple[str, ...] = (
        f"valid only while |d rho_i/dt| <= phi = {params.phi:g} (Theorem 1's assumption; errata 7)",
    )
    if vertex_model == "small_error":
        notes += (
            "vertex model B at e_x = e_y = 0: a small-error certificate, no proof for errors of metres (errata 5)",
        )
    return VerificationReport(True, tuple(checks), notes)


def verify_bounded(
    space: SchedulingSpace, params: BoundedParameters, F: np.ndarray, certificate: Mapping[str, np.ndarray]
) -> VerificationReport:
    """Re-check the bounded PDC design for the gains F actually used (Y_i = F_i Q)."""
    sub, to_sub = bounded_subspace(space)
    A, B = vertex_matrices(sub, "small_error")
    Q = certificate["Q"]
    first = np.array([int(np.flatnonzero(to_sub == k)[0]) for k in range(sub.n_vertices)])
    F_sub = F[first]
    Y = F_sub @ Q
    blocks = pdc_blocks(A, B, params, {"Q": Q, "Y": Y})
    i, j = pdc_pairs(sub.n_vertices)
    pair_labels = [f"{a}" if a == b else f"{a}+{b}" for a, b in zip(i, j)]
    # the decay rate that Q and F certify: Theta(alpha) = L + c alpha Q <= 0 for every block
    L = blocks["decay"] - 2.0 * params.decay_rate * np.where(i == j, 1.0, 2.0)[:, None, None] * Q
    corners = initial_error_corners(params.initial_error)
    try:
        Qi_half = np.linalg.inv(np.linalg.cholesky(Q))
    except np.linalg.LinAlgError:  # Q not > 0: no ellipsoid, so no rate, input bound or containment (NaN fails)
        certified_rate = np.full(len(i), np.nan)
        worst_input = np.full((sub.n_vertices, 2), np.nan)
        level = np.full(len(corners), np.nan)
    else:
        scaled = Qi_half @ L @ Qi_half.T
        certified_rate = np.linalg.eigvalsh(-0.5 * (scaled + _t(scaled)))[:, 0] / (2.0 * np.where(i == j, 1.0, 2.0))
        worst_input = np.sqrt(np.einsum("mka,ab,mkb->mk", F_sub, Q, F_sub))
        scaled_corners = corners @ Qi_half.T
        level = np.einsum("ca,ca->c", scaled_corners, scaled_corners)
    checks = [
        definiteness_check("Q (ellipsoid e^T Q^-1 e <= 1), smallest eigenvalue", Q[None], +1),
        bound_check(
            "F_i equal on vertices that share (omega_r, v_r, e_c) (relative mismatch)",
            _relative_mismatch(F, F_sub[to_sub]),
            CONSISTENCY_TOL,
        ),
        bound_check("stored Y_i = F_i Q (relative mismatch)", _relative_mismatch(certificate["Y"], Y), CONSISTENCY_TOL),
        definiteness_check(
            f"Theta blocks at alpha = {params.decay_rate:g}, largest eigenvalue", blocks["decay"], -1, pair_labels
        ),
        bound_check(
            f"{RATE_CHECK} Theta block",
            certified_rate,
            params.decay_rate,
            upper=False,
            labels=pair_labels,
        ),
        bound_check("max |v_b| on the ellipsoid, per vertex", worst_input[:, 0], float(params.feedback_bounds[0])),
        bound_check("max |omega_b| on the ellipsoid, per vertex", worst_input[:, 1], float(params.feedback_bounds[1])),
        bound_check("initial-error corners: e^T Q^-1 e", level, 1.0),
    ]
    vr_ec = sub.vertices()[:, [1, 2]].prod(axis=1).max()
    wr = np.abs(sub.bounds[0]).max()
    notes = (
        "local certificate: quadratic V on the small-error model (B at e_x = e_y = 0); valid for "
        "errors inside the ellipsoid only",
        f"bounds hold for u_b; the applied command adds the feedforward: |v| <= "
        f"{vr_ec + params.feedback_bounds[0]:.3g}, |omega| <= {wr + params.feedback_bounds[1]:.3g}"
        f" over the box, against robot limits {params.robot_limits[0]:g}, "
        f"{params.robot_limits[1]:g}: the runtime must saturate",
    )
    return VerificationReport(True, tuple(checks), notes)


def verify_certificate(
    formulation: str,
    space: SchedulingSpace,
    params: TheoremOneParameters | BoundedParameters,
    F: np.ndarray,
    certificate: Mapping[str, np.ndarray],
) -> VerificationReport:
    if isinstance(params, BoundedParameters):
        return verify_bounded(space, params, F, certificate)
    return verify_theorem1(space, VERTEX_MODEL[formulation], params, F, certificate)
