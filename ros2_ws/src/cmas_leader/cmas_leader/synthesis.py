"""Offline synthesis of the leader's vertex gains F_i (Section 4, Theorem 1), ROS-free.

Three formulations, chosen by the ``formulation`` key of a YAML config:

``paper``
    Theorem 1 exactly as printed (errata "Conventions"): unknowns N, O (3x3), K (2x3), I (2x2,
    full), X (3x3 symmetric), S_i = I F_i (2x3), P_i = P_i^T; LMIs (23), (24) with Psi_i of (25)-(26)
    on the full vertex model of eq. (18). With the paper's data it is infeasible (errata 4); the
    result then carries a data-only diagnosis.
``repaired``
    The same LMIs on the small-error vertex model (B_i at e_x = e_y = 0) with v_r bounded away
    from 0 (errata 5).
``bounded``
    A quadratic PDC design on the vertices of the small-error model (omega_r, v_r, e_c): a common
    V = e^T Q^-1 e with decay rate alpha, an invariant ellipsoid {V <= 1} that holds a box of
    initial errors, and |v_b| <= vbar, |omega_b| <= wbar on it. Its 2**3 gains are mapped to the
    2**p vertices of the scheduling space, so one gain-file format and one controller serve all.

Every LMI is written once as a numpy function of the unknowns (``theorem1_blocks``,
``pdc_blocks``). The CVXPY problem is that function's exact affine map (read off by evaluating it
on unit vectors), and the numpy re-check after the solve evaluates the same function at the
solver's answer, so what is verified is what was posed.
"""

from __future__ import annotations

import difflib
import threading
import time
import warnings
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from cmas_leader.qlpv import (
    SIGNALS,
    SchedulingSpace,
    SchedulingSpaceError,
    model_variables,
    vertex_matrices,
)

FORMULATIONS = ("paper", "repaired", "bounded")
#: config name -> CVXPY solver name
SOLVERS = {"clarabel": "CLARABEL", "scs": "SCS"}
VERTEX_MODEL = {"paper": "full", "repaired": "small_error", "bounded": "small_error"}
#: the bounded design asks the solver for this much more than the specification, so that the
#: numpy re-check of the exact specification has room for the solver's tolerance
SPEC_SLACK = 1e-3

Progress = Callable[[str], None]


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------

class FieldError(ValueError):
    """Bad input in a file: the message names the file (``source``) and the field."""

    def __init__(self, source: str, field_name: str, message: str):
        self.source, self.field, self.detail = source, field_name, message
        super().__init__(f"{source}: {field_name}: {message}")


class ConfigError(FieldError):
    """A synthesis config that cannot be used."""


def read_source(path: str | Path, error: type[FieldError]) -> str:
    """The text of ``path``; a missing or unreadable file is ``error(path, "file", ...)``."""
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        raise error(str(path), "file", "not found") from None
    except OSError as exc:
        raise error(str(path), "file", f"cannot be read ({exc.strerror})") from None


@dataclass(frozen=True)
class TheoremOneParameters:
    """The given data of Theorem 1: G (3x2), mu, phi (bound on |d rho/dt|), sigma; and the
    strictness margin (the LMIs are homogeneous, so margin 1 is as good as any)."""

    G: np.ndarray
    mu: float
    phi: float
    sigma: float
    margin: float

    def to_dict(self) -> dict:
        return {"G": self.G.tolist(), "mu": self.mu, "phi": self.phi, "sigma": self.sigma,
                "margin": self.margin}


@dataclass(frozen=True)
class BoundedParameters:
    """The bounded PDC design: |u_b| bounds on the ellipsoid, the initial-error box it holds,
    the decay rate alpha of V = e^T Q^-1 e (dV/dt <= -2 alpha V) and the robot's own limits."""

    feedback_bounds: np.ndarray  # [vbar_b, wbar_b]
    initial_error: np.ndarray  # half-widths of the box of [e_x, e_y, e_s]
    decay_rate: float
    robot_limits: np.ndarray  # [v_max, omega_max] the runtime saturates at

    def to_dict(self) -> dict:
        return {
            "feedback_bounds": dict(zip(("v_b", "omega_b"), self.feedback_bounds.tolist())),
            "initial_error": dict(zip(("e_x", "e_y", "e_s"), self.initial_error.tolist())),
            "decay_rate": self.decay_rate,
            "robot_limits": dict(zip(("v", "omega"), self.robot_limits.tolist())),
        }


@dataclass(frozen=True)
class SynthesisConfig:
    formulation: str
    space: SchedulingSpace
    parameters: TheoremOneParameters | BoundedParameters
    solver: str = "clarabel"
    source: str = "<config>"

    @property
    def vertex_model(self) -> str:
        return VERTEX_MODEL[self.formulation]


_COMMON_KEYS = ("formulation", "scheduling", "solver")
PARAMETER_KEYS = {
    "paper": ("G", "mu", "phi", "sigma", "margin"),
    "repaired": ("G", "mu", "phi", "sigma", "margin"),
    "bounded": ("feedback_bounds", "initial_error", "decay_rate", "robot_limits"),
}


class FieldReader:
    """Typed, named access to a config mapping: every failure names the file and the field."""

    def __init__(self, source: str, error: type[ValueError] = ConfigError):
        self.source, self.error = source, error

    def fail(self, name: str, message: str) -> ValueError:
        return self.error(self.source, name, message)

    def check_keys(self, data: Mapping, expected: Sequence[str], where: str = "") -> None:
        for key in data:
            if key not in expected:
                near = difflib.get_close_matches(str(key), expected, n=1)
                hint = f" (did you mean '{near[0]}'?)" if near else ""
                raise self.fail(f"{where}{key}",
                                f"unknown key{hint}; expected {', '.join(expected)}")
        for key in expected:
            if key not in data:
                raise self.fail(f"{where}{key}", "missing (every parameter must be explicit)")

    def number(self, value: Any, name: str, *, minimum: float | None = None,
               strict: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(name, f"expected a number, got {value!r}")
        value = float(value)
        if not np.isfinite(value):
            raise self.fail(name, f"expected a finite number, got {value}")
        if minimum is not None and (value <= minimum if strict else value < minimum):
            raise self.fail(name, f"expected a number {'>' if strict else '>='} {minimum:g}, "
                                  f"got {value:g}")
        return value

    def matrix(self, value: Any, name: str, shape: tuple[int, int]) -> np.ndarray:
        rows, cols = shape
        expected = f"a {rows}x{cols} matrix ({rows} rows of {cols} numbers)"
        if not isinstance(value, list) or len(value) != rows:
            got = f"{len(value)} rows" if isinstance(value, list) else repr(value)
            raise self.fail(name, f"expected {expected}, got {got}")
        out = np.empty(shape)
        for r, row in enumerate(value):
            if not isinstance(row, list) or len(row) != cols:
                raise self.fail(f"{name}[{r}]", f"expected a row of {cols} numbers, got {row!r}")
            for c, entry in enumerate(row):
                out[r, c] = self.number(entry, f"{name}[{r}][{c}]")
        return out

    def named_numbers(self, value: Any, name: str, keys: Sequence[str], *,
                      minimum: float = 0.0) -> np.ndarray:
        if not isinstance(value, Mapping):
            raise self.fail(name, f"expected a mapping with keys {', '.join(keys)}, got {value!r}")
        self.check_keys(value, keys, where=f"{name}.")
        return np.array([self.number(value[k], f"{name}.{k}", minimum=minimum, strict=True)
                         for k in keys])


def parse_space(fields: FieldReader, value: Any, name: str = "scheduling") -> SchedulingSpace:
    """A ``{variable: [lower, upper]}`` mapping (in zeta order) as a SchedulingSpace."""
    if not isinstance(value, Mapping) or not value:
        raise fields.fail(name, "expected a mapping of scheduling variable -> [lower, upper] "
                                "in zeta order")
    names, bounds = [], []
    for key, pair in value.items():
        if key not in SIGNALS:
            near = difflib.get_close_matches(str(key), SIGNALS, n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            raise fields.fail(f"{name}.{key}",
                              f"unknown scheduling variable{hint}; expected one of "
                              f"{', '.join(SIGNALS)}")
        if not isinstance(pair, list) or len(pair) != 2:
            raise fields.fail(f"{name}.{key}", f"expected [lower, upper], got {pair!r}")
        lo = fields.number(pair[0], f"{name}.{key}[0]")
        hi = fields.number(pair[1], f"{name}.{key}[1]")
        if not lo < hi:
            raise fields.fail(f"{name}.{key}",
                              f"lower bound {lo:g} must be < upper bound {hi:g}")
        names.append(str(key))
        bounds.append([lo, hi])
    try:
        return SchedulingSpace(tuple(names), np.array(bounds))
    except SchedulingSpaceError as exc:
        raise fields.fail(name, str(exc)) from None


def parameters_from_mapping(fields: FieldReader, formulation: str, data: Mapping,
                            where: str = "") -> TheoremOneParameters | BoundedParameters:
    """The formulation's given data from ``data`` (exactly the keys of PARAMETER_KEYS)."""
    fields.check_keys(data, PARAMETER_KEYS[formulation], where=where)
    if formulation == "bounded":
        params = BoundedParameters(
            feedback_bounds=fields.named_numbers(data["feedback_bounds"],
                                                 f"{where}feedback_bounds", ("v_b", "omega_b")),
            initial_error=fields.named_numbers(data["initial_error"], f"{where}initial_error",
                                               ("e_x", "e_y", "e_s")),
            decay_rate=fields.number(data["decay_rate"], f"{where}decay_rate", minimum=0.0,
                                     strict=True),
            robot_limits=fields.named_numbers(data["robot_limits"], f"{where}robot_limits",
                                              ("v", "omega")),
        )
        if params.initial_error[2] > 1.0:
            raise fields.fail(f"{where}initial_error.e_s", "e_s = sin(heading error) is at most 1")
        return params
    return TheoremOneParameters(
        G=fields.matrix(data["G"], f"{where}G", (3, 2)),
        mu=fields.number(data["mu"], f"{where}mu"),
        phi=fields.number(data["phi"], f"{where}phi", minimum=0.0),
        sigma=fields.number(data["sigma"], f"{where}sigma"),
        margin=fields.number(data["margin"], f"{where}margin", minimum=0.0, strict=True),
    )


def config_from_mapping(data: Any, source: str = "<config>") -> SynthesisConfig:
    """Validate a parsed config (strict keys, shapes, ranges) into a SynthesisConfig."""
    fields = FieldReader(source)
    if not isinstance(data, Mapping):
        raise fields.fail("<top level>", "expected a mapping of keys to values")
    formulation = data.get("formulation")
    if formulation not in FORMULATIONS:
        raise fields.fail("formulation", f"expected one of {', '.join(FORMULATIONS)}, "
                                         f"got {formulation!r}")
    fields.check_keys(data, _COMMON_KEYS + PARAMETER_KEYS[formulation])
    solver = data["solver"]
    if solver not in SOLVERS:
        raise fields.fail("solver", f"expected one of {', '.join(SOLVERS)}, got {solver!r}")
    space = parse_space(fields, data["scheduling"])
    missing = [n for n in model_variables(VERTEX_MODEL[formulation]) if n not in space.names]
    if missing:
        raise fields.fail("scheduling", f"the {formulation} formulation needs the scheduling "
                                        f"variables {', '.join(missing)}")
    params = parameters_from_mapping(fields, formulation,
                                     {k: data[k] for k in PARAMETER_KEYS[formulation]})
    return SynthesisConfig(formulation, space, params, solver, source)


def load_config(path: str | Path) -> SynthesisConfig:
    """Read and validate a YAML synthesis config; errors are ConfigError naming file and field."""
    import yaml

    path = Path(path)
    source = str(path)
    text = read_source(path, ConfigError)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "YAML"
        raise ConfigError(source, where, f"not valid YAML ({getattr(exc, 'problem', exc)})") \
            from None
    return config_from_mapping(data, source)


# --------------------------------------------------------------------------------------------
# Unknowns and LMI families
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Unknowns:
    """The LMI unknowns laid out in one flat vector; symmetric ones by their upper triangle."""

    specs: tuple[tuple[str, tuple[int, ...], bool], ...]

    def _size(self, shape: tuple[int, ...], symmetric: bool) -> int:
        if symmetric:
            n = shape[-1]
            return int(np.prod(shape[:-2], dtype=int)) * n * (n + 1) // 2
        return int(np.prod(shape, dtype=int))

    @property
    def size(self) -> int:
        return sum(self._size(s, sym) for _, s, sym in self.specs)

    def unpack(self, z: np.ndarray) -> dict[str, np.ndarray]:
        out, offset = {}, 0
        for name, shape, symmetric in self.specs:
            k = self._size(shape, symmetric)
            chunk = np.asarray(z[offset:offset + k], dtype=float)
            offset += k
            if symmetric:
                n = shape[-1]
                iu = np.triu_indices(n)
                m = np.zeros(shape)
                tri = chunk.reshape(shape[:-2] + (len(iu[0]),))
                m[..., iu[0], iu[1]] = tri
                m[..., iu[1], iu[0]] = tri
                out[name] = m
            else:
                out[name] = chunk.reshape(shape)
        return out


LmiFunction = Callable[[Mapping[str, np.ndarray]], dict[str, np.ndarray]]


def _t(m: np.ndarray) -> np.ndarray:
    return np.swapaxes(m, -1, -2)


def _block(rows: list[list[np.ndarray]]) -> np.ndarray:
    """np.block over the last two axes of stacks of matrices."""
    return np.concatenate([np.concatenate(r, axis=-1) for r in rows], axis=-2)


def theorem1_unknowns(n_vertices: int, with_S: bool = True) -> Unknowns:
    specs = [("N", (3, 3), False), ("O", (3, 3), False), ("K", (2, 3), False),
             ("I", (2, 2), False), ("X", (3, 3), True)]
    if with_S:
        specs.append(("S", (n_vertices, 2, 3), False))
    specs.append(("P", (n_vertices, 3, 3), True))
    return Unknowns(tuple(specs))


def theorem1_blocks(A: np.ndarray, B: np.ndarray, params: TheoremOneParameters,
                    c: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The matrices of Theorem 1 at every vertex (they are linear in the unknowns ``c``).

    ``Psi`` (l, 8, 8), eqs. (25)-(26), must be < 0; ``lyapunov`` (l, 3, 3), the left side of
    (23), must be > 0; ``P`` (l, 3, 3) must be > 0.
    """
    G, mu, phi, sigma = params.G, params.mu, params.phi, params.sigma
    N, O, K, I, X, S, P = (c[k] for k in ("N", "O", "K", "I", "X", "S", "P"))
    l = A.shape[0]
    GS = G @ S
    NA = N @ A
    KB = K @ B
    psi11 = phi * X + GS + _t(GS) - (NA + _t(NA))
    psi21 = N.T + P - O @ A + sigma * GS
    psi22 = np.broadcast_to(O + O.T, (l, 3, 3))
    psi31 = -_t(B) @ N.T - K @ A + I.T @ G.T + mu * S
    psi32 = sigma * I.T @ G.T + K - _t(B) @ O.T
    psi33 = mu * (I + I.T) - KB - _t(KB)
    psi = _block([[psi11, _t(psi21), _t(psi31)],
                  [psi21, psi22, _t(psi32)],
                  [psi31, psi32, psi33]])
    return {"Psi": psi, "lyapunov": P - P.mean(axis=0) + X / l, "P": P}


def pdc_unknowns(n_vertices: int) -> Unknowns:
    return Unknowns((("Q", (3, 3), True), ("Y", (n_vertices, 2, 3), False)))


def initial_error_corners(half_widths: np.ndarray) -> np.ndarray:
    """The corners of the initial-error box, one of each +/- pair (the ellipsoid is symmetric)."""
    signs = np.array([(1.0,) + s for s in product((1.0, -1.0), repeat=2)])
    return signs * half_widths


def pdc_pairs(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), i <= j, of the relaxed double-sum conditions."""
    i, j = np.triu_indices(m)
    return i, j


def pdc_blocks(A: np.ndarray, B: np.ndarray, params: BoundedParameters,
               c: Mapping[str, np.ndarray], *, slack: float = 0.0) -> dict[str, np.ndarray]:
    """The bounded PDC design's matrices (affine in the unknowns Q, Y_i = F_i Q).

    ``decay`` (Theta_ii, Theta_ij + Theta_ji for i < j, with Theta_ij = A_i Q + Q A_i^T
    - B_i Y_j - Y_j^T B_i^T + 2 alpha Q) must be <= 0; ``input`` ([[ubar_k^2, Y_i[k]],
    [Y_i[k]^T, Q]]) and ``containment`` ([[1, c^T], [c, Q]] at the initial-error corners) must be
    >= 0; ``Q`` must be > 0. ``slack`` tightens every specification by that fraction.
    """
    Q, Y = c["Q"], c["Y"]
    m = A.shape[0]
    alpha = params.decay_rate * (1.0 + slack)
    AQ = A @ Q
    BY = B[:, None] @ Y[None, :]  # (m, m, 3, 3): B_i Y_j
    theta = (AQ + _t(AQ))[:, None] - BY - _t(BY) + 2.0 * alpha * Q
    i, j = pdc_pairs(m)
    decay = np.where((i == j)[:, None, None], theta[i, j], theta[i, j] + theta[j, i])
    ubar2 = (params.feedback_bounds * (1.0 - slack)) ** 2
    rows = Y.reshape(m * 2, 1, 3)  # row k of Y_i at index 2 i + k
    corner_scale = 1.0 / np.sqrt(1.0 - slack)  # holds the corners with V <= 1 - slack
    corners = (initial_error_corners(params.initial_error) * corner_scale)[:, None, :]
    q = np.broadcast_to(Q, (m * 2, 3, 3))
    input_blocks = _block([[np.tile(ubar2, m)[:, None, None], rows], [_t(rows), q]])
    qc = np.broadcast_to(Q, (corners.shape[0], 3, 3))
    contain = _block([[np.ones((corners.shape[0], 1, 1)), corners], [_t(corners), qc]])
    return {"decay": decay, "input": input_blocks, "containment": contain, "Q": Q[None]}


# --------------------------------------------------------------------------------------------
# CVXPY problem from the numpy LMI functions
# --------------------------------------------------------------------------------------------

def affine_maps(unknowns: Unknowns, lmis: LmiFunction) -> dict[str, tuple[Any, np.ndarray, tuple]]:
    """For each LMI family: (C, c0, shape) with vec(blocks(z)) = C z + c0 exactly."""
    import scipy.sparse as sp

    n = unknowns.size
    zero = lmis(unknowns.unpack(np.zeros(n)))
    columns: dict[str, list[np.ndarray]] = {k: [] for k in zero}
    unit = np.zeros(n)
    for k in range(n):
        unit[k] = 1.0
        values = lmis(unknowns.unpack(unit))
        unit[k] = 0.0
        for name, blocks in values.items():
            columns[name].append((blocks - zero[name]).ravel())
    return {name: (sp.csc_matrix(np.stack(columns[name], axis=1)), zero[name].ravel(),
                   zero[name].shape) for name in zero}


def _cvxpy_constraints(z, maps, senses: Mapping[str, tuple[int, float]]):
    """PSD constraints sense * (blocks) >= margin * I for every block of every family."""
    import cvxpy as cp

    constraints = []
    for name, (C, c0, shape) in maps.items():
        sense, margin = senses[name]
        m, k, _ = shape
        flat = C @ z + c0
        eye = margin * np.eye(k)
        for b in range(m):
            block = cp.reshape(flat[b * k * k:(b + 1) * k * k], (k, k), order="C")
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
        return {"name": self.name, "status": self.status, "solve_time_s": self.solve_time,
                "wall_time_s": self.wall_time}


class _Ticker:
    """Reports elapsed time through ``progress`` every ``every`` seconds while a solve runs."""

    def __init__(self, progress: Progress | None, label: str, every: float = 5.0):
        self.progress, self.label, self.every = progress, label, every
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self):
        if self.progress is not None:
            start = time.perf_counter()

            def run():
                while not self._stop.wait(self.every):
                    self.progress(f"{self.label} ... {time.perf_counter() - start:.0f} s")

            self._thread = threading.Thread(target=run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def solve_lmis(unknowns: Unknowns, lmis: LmiFunction, senses: Mapping[str, tuple[int, float]],
               solver: str, progress: Progress | None = None, label: str = "") -> SolverRun:
    """Pose ``sense * blocks >= margin I`` for every family (a feasibility problem) and solve."""
    import cvxpy as cp

    start = time.perf_counter()
    maps = affine_maps(unknowns, lmis)
    z = cp.Variable(unknowns.size)
    problem = cp.Problem(cp.Minimize(0), _cvxpy_constraints(z, maps, senses))
    n_lmis = sum(shape[0] for _, _, shape in maps.values())
    cvx_solver = SOLVERS[solver]
    if progress:
        progress(f"synth: {label}{n_lmis} LMIs in {unknowns.size} unknowns; solving with "
                 f"{cvx_solver} ...")
    with _Ticker(progress, f"synth: still solving with {cvx_solver}"):
        try:
            with warnings.catch_warnings():
                # an inaccurate status is reported as such and the answer is re-checked anyway
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                problem.solve(solver=cvx_solver)
        except cp.error.SolverError as exc:
            return SolverRun(cvx_solver, f"solver_error: {exc}", float("nan"),
                             time.perf_counter() - start, None)
    wall = time.perf_counter() - start
    stats = problem.solver_stats
    solve_time = float(stats.solve_time) if stats and stats.solve_time is not None else wall
    value = None if z.value is None else np.array(z.value)
    if progress:
        progress(f"synth: {cvx_solver} {problem.status} (solver {solve_time:.2f} s, "
                 f"total {wall:.2f} s)")
    return SolverRun(cvx_solver, str(problem.status), solve_time, wall, value)


def is_infeasible_status(status: str) -> bool:
    return status.startswith("infeasible")


# --------------------------------------------------------------------------------------------
# Verification (numpy, after every solve and from any gain file)
# --------------------------------------------------------------------------------------------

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
        d = {"name": self.name, "requirement": self.requirement, "worst": self.worst,
             "passed": self.ok, "values": list(self.values),
             "value_passed": list(self.passed)}
        if self.labels:
            d["labels"] = list(self.labels)
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "Check":
        return cls(d["name"], d["requirement"], tuple(d["values"]),
                   tuple(bool(p) for p in d["value_passed"]), tuple(d.get("labels", ())))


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
        return {"certified": self.certified, "passed": self.passed,
                "checks": [c.to_dict() for c in self.checks], "notes": list(self.notes)}

    @classmethod
    def from_dict(cls, d: Mapping) -> "VerificationReport":
        return cls(bool(d["certified"]), tuple(Check.from_dict(c) for c in d["checks"]),
                   tuple(d.get("notes", ())))


def _tolerance(blocks: np.ndarray) -> np.ndarray:
    """What an eigenvalue must clear to be a sign and not rounding: 100 n eps ||block||_2."""
    k = blocks.shape[-1]
    return 100.0 * k * np.finfo(float).eps * np.linalg.norm(blocks, ord=2, axis=(-2, -1))


def definiteness_check(name: str, blocks: np.ndarray, sense: int,
                       labels: Sequence[str] = ()) -> Check:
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


def bound_check(name: str, values: np.ndarray, limit: float, upper: bool = True,
                labels: Sequence[str] = ()) -> Check:
    values = np.asarray(values, dtype=float).ravel()
    passed = values <= limit if upper else values >= limit
    return Check(name, f"{'<=' if upper else '>='} {limit:.6g}", tuple(values.tolist()),
                 tuple(passed.tolist()), tuple(labels))


def negative_check(name: str, values: np.ndarray, labels: Sequence[str] = ()) -> Check:
    values = np.asarray(values, dtype=float).ravel()
    return Check(name, "< 0", tuple(values.tolist()), tuple((values < 0).tolist()),
                 tuple(labels))


def _relative_mismatch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-block ||a - b|| / max(||a||, ||b||, tiny)."""
    axes = tuple(range(1, a.ndim))
    diff = np.sqrt(((a - b) ** 2).sum(axis=axes))
    scale = np.maximum(np.sqrt((a ** 2).sum(axis=axes)), np.sqrt((b ** 2).sum(axis=axes)))
    return diff / np.maximum(scale, 1e-300)


CONSISTENCY_TOL = 1e-8


def verify_theorem1(space: SchedulingSpace, vertex_model: str, params: TheoremOneParameters,
                    F: np.ndarray, certificate: Mapping[str, np.ndarray]) -> VerificationReport:
    """Re-check Theorem 1 for the gains F actually used: Psi_i built with S_i = I F_i."""
    A, B = vertex_matrices(space, vertex_model)
    labels = [str(i) for i in range(space.n_vertices)]
    I = certificate["I"]
    c = dict(certificate)
    c["S"] = I @ F
    blocks = theorem1_blocks(A, B, params, c)
    checks = [
        definiteness_check("Psi_i (24), largest eigenvalue", blocks["Psi"], -1, labels),
        definiteness_check("P_i, smallest eigenvalue", blocks["P"], +1, labels),
        definiteness_check("(23) block P_d - sum P_i/l + X/l, smallest eigenvalue",
                           blocks["lyapunov"], +1, labels),
        bound_check("S_i = I F_i (relative mismatch of the stored S_i)",
                    _relative_mismatch(certificate["S"], c["S"]), CONSISTENCY_TOL,
                    labels=labels),
        bound_check("symmetry of X and P_i (relative asymmetry)",
                    _relative_mismatch(np.concatenate([certificate["X"][None], certificate["P"]]),
                                       _t(np.concatenate([certificate["X"][None],
                                                          certificate["P"]]))),
                    CONSISTENCY_TOL),
        bound_check("condition number of I (F_i = I^-1 S_i)", np.array([np.linalg.cond(I)]),
                    1e12),
        negative_check("frozen vertex closed loops A_i - B_i F_i, max Re eig (implied by "
                       "Psi_i < 0)", np.linalg.eigvals(A - B @ F).real.max(axis=1), labels),
    ]
    notes = (f"valid only while |d rho_i/dt| <= phi = {params.phi:g} (Theorem 1's assumption; "
             "errata 7)",)
    if vertex_model == "small_error":
        notes += ("vertex model B at e_x = e_y = 0: a small-error certificate, no proof for "
                  "errors of metres (errata 5)",)
    return VerificationReport(True, tuple(checks), notes)


def bounded_subspace(space: SchedulingSpace) -> tuple[SchedulingSpace, np.ndarray]:
    """The (omega_r, v_r, e_c) box the bounded design lives on and the full -> sub vertex map."""
    return space.subspace(model_variables("small_error"))


def verify_bounded(space: SchedulingSpace, params: BoundedParameters, F: np.ndarray,
                   certificate: Mapping[str, np.ndarray]) -> VerificationReport:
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
    Qi_half = np.linalg.inv(np.linalg.cholesky(Q))
    scaled = Qi_half @ L @ Qi_half.T
    certified_rate = np.linalg.eigvalsh(-0.5 * (scaled + _t(scaled)))[:, 0] / (
        2.0 * np.where(i == j, 1.0, 2.0))
    worst_input = np.sqrt(np.einsum("mka,ab,mkb->mk", F_sub, Q, F_sub))
    Qinv = np.linalg.inv(Q)
    corners = initial_error_corners(params.initial_error)
    level = np.einsum("ca,ab,cb->c", corners, Qinv, corners)
    checks = [
        definiteness_check("Q (ellipsoid e^T Q^-1 e <= 1), smallest eigenvalue", Q[None], +1),
        bound_check("F_i equal on vertices that share (omega_r, v_r, e_c) (relative mismatch)",
                    _relative_mismatch(F, F_sub[to_sub]), CONSISTENCY_TOL),
        bound_check("stored Y_i = F_i Q (relative mismatch)",
                    _relative_mismatch(certificate["Y"], Y), CONSISTENCY_TOL),
        definiteness_check(f"Theta blocks at alpha = {params.decay_rate:g}, largest eigenvalue",
                           blocks["decay"], -1, pair_labels),
        bound_check("decay rate certified by each Theta block", certified_rate,
                    params.decay_rate, upper=False, labels=pair_labels),
        bound_check("max |v_b| on the ellipsoid, per vertex", worst_input[:, 0],
                    float(params.feedback_bounds[0])),
        bound_check("max |omega_b| on the ellipsoid, per vertex", worst_input[:, 1],
                    float(params.feedback_bounds[1])),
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


def verify_certificate(formulation: str, space: SchedulingSpace,
                       params: TheoremOneParameters | BoundedParameters, F: np.ndarray,
                       certificate: Mapping[str, np.ndarray]) -> VerificationReport:
    if formulation == "bounded":
        return verify_bounded(space, params, F, certificate)
    return verify_theorem1(space, VERTEX_MODEL[formulation], params, F, certificate)


# --------------------------------------------------------------------------------------------
# Diagnosis of an infeasible Theorem 1 (data only)
# --------------------------------------------------------------------------------------------

def multiplier_closed_loops(A: np.ndarray, B: np.ndarray, params: TheoremOneParameters):
    """F0_i = (sigma G^T B_i + mu I)^-1 G^T (I + sigma A_i): on the subspace where both
    multiplier terms of (27) vanish, Psi_i < 0 forces A_i - B_i F0_i Hurwitz (errata 4).

    Returns (det(sigma G^T B_i + mu I), F0 (nan where singular), max Re eig(A_i - B_i F0_i)).
    """
    G, mu, sigma = params.G, params.mu, params.sigma
    M = sigma * G.T @ B + mu * np.eye(2)
    det = np.linalg.det(M)
    F0 = np.full((A.shape[0], 2, 3), np.nan)
    rate = np.full(A.shape[0], np.inf)
    ok = np.abs(det) > 1e-12 * np.abs(M).max(axis=(1, 2)) ** 2
    F0[ok] = np.linalg.solve(M[ok], G.T @ (np.eye(3) + sigma * A[ok]))
    rate[ok] = np.linalg.eigvals(A[ok] - B[ok] @ F0[ok]).real.max(axis=1)
    return det, F0, rate


def structural_vertices(A: np.ndarray, params: TheoremOneParameters) -> list[tuple[int, int]]:
    """(vertex, state k) where A_i's column k and G's row k are zero: Psi_i[k, k] = phi X_kk."""
    out = []
    zero_g = np.all(params.G == 0, axis=1)
    for i in range(A.shape[0]):
        for k in np.flatnonzero(zero_g & np.all(A[i] == 0, axis=0)):
            out.append((i, int(k)))
    return out


def _common_values(space: SchedulingSpace, indices: Sequence[int]) -> list[str]:
    if not len(indices):
        return []
    bits = space.vertex_bits()[list(indices)]
    vals = space.vertices()[list(indices)]
    return [f"{n} = {vals[0, j]:g}" for j, n in enumerate(space.names)
            if np.all(bits[:, j] == bits[0, j])]


def _ranges(indices: Sequence[int]) -> str:
    out, idx = [], sorted(indices)
    start = prev = None
    for i in idx + [None]:
        if start is None:
            start = prev = i
        elif i is not None and i == prev + 1:
            prev = i
        else:
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = prev = i
    return ", ".join(out)


STATE_NAMES = ("e_x", "e_y", "e_s")


@dataclass(frozen=True)
class Theorem1Diagnosis:
    """Why Theorem 1 cannot hold on this data, from the data alone."""

    space: SchedulingSpace
    vertex_model: str
    structural: tuple[tuple[int, int], ...]  # (vertex, state) with Psi_i[k,k] = phi X_kk
    multiplier_det: np.ndarray  # det(sigma G^T B_i + mu I) per vertex
    hurwitz_rate: np.ndarray  # max Re eig(A_i - B_i F0_i) per vertex (inf if singular)
    solver_status: str
    sigma_GT: np.ndarray  # sigma G^T, for locating where the multiplier turns singular
    mu: float

    @property
    def failing_vertices(self) -> tuple[int, ...]:
        """Vertices that violate the necessary condition: A_i - B_i F0_i not Hurwitz."""
        return tuple(int(i) for i in np.flatnonzero(~(self.hurwitz_rate < 0)))

    @property
    def proves_infeasible(self) -> bool:
        return bool(self.structural) or bool(self.failing_vertices)

    def _sign_change(self) -> tuple[str, float, str] | None:
        """(variable, zero, text) when det(sigma G^T B_i + mu I) changes sign with one variable."""
        det = self.multiplier_det
        if np.all(det > 0) or np.all(det < 0):
            return None
        bits = self.space.vertex_bits()
        neg = det < 0
        first = int(np.argmax(neg))
        for j, name in enumerate(self.space.names):
            if not np.all(neg == (bits[:, j] == bits[first, j])):
                continue
            lo, hi = self.space.bounds[j]
            side = lo if bits[first, j] == 0 else hi
            zero = self._det_zero(first, j)
            return name, zero, (
                f"det(sigma G^T B_i + mu I) < 0 at the {int(neg.sum())} vertices with {name} = "
                f"{side:g} and > 0 at the others: sigma G^T B(zeta) + mu I is singular at "
                f"{name} = {zero:.4g}, inside [{lo:g}, {hi:g}], so the multiplier "
                f"[G; sigma G; mu I] I cannot serve the whole box")
        return "", float("nan"), (f"det(sigma G^T B_i + mu I) changes sign between vertices "
                                  f"({int(neg.sum())} negative): it is singular inside the box")

    def _det_zero(self, vertex: int, j: int) -> float:
        """Where det(sigma G^T B + mu I) vanishes on the edge from ``vertex`` along variable j."""
        from cmas_leader.qlpv import input_matrix

        zeta = self.space.vertices()[vertex].copy()
        lo, hi = self.space.bounds[j]

        def det(x: float) -> float:
            zeta[j] = x
            B = input_matrix(self.space, zeta, self.vertex_model)
            return float(np.linalg.det(self.sigma_GT @ B + self.mu * np.eye(2)))

        a, b = lo, hi
        for _ in range(100):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if np.sign(det(mid)) == np.sign(det(a)) else (a, mid)
        return 0.5 * (a + b)

    def render(self) -> str:
        s = self.space
        l = s.n_vertices
        lines = [f"Theorem 1 ({self.vertex_model} vertex model, {l} vertices) is infeasible: "
                 f"the solver reports '{self.solver_status}'."]
        if not self.proves_infeasible:
            lines.append("The data-only necessary conditions hold at every vertex; the solver's "
                         "verdict is not explained by them (try the other solver, or relax G, mu, "
                         "sigma, phi).")
            return "\n".join(lines)
        lines.append("Why, from the data alone (no solver involved):")
        step = 1
        struct_v = sorted({i for i, _ in self.structural})
        if struct_v:
            states = sorted({STATE_NAMES[k] for _, k in self.structural})
            common = _common_values(s, struct_v)
            lines.append(
                f" {step}. At {len(struct_v)} vertices ({_ranges(struct_v)}; all with "
                f"{', '.join(common) or 'no common value'}) the {'/'.join(states)} column of A_i "
                f"and the {'/'.join(states)} row of G are zero, so Psi_i[{states[0]},{states[0]}]"
                f" = phi X[{states[0]},{states[0]}]; summing (23) over delta gives X > 0, so "
                f"Psi_i < 0 is impossible there, whatever the solver.")
            step += 1
        fail = self.failing_vertices
        if fail:
            lines.append(
                f" {step}. Necessary condition: where both multiplier terms of (27) vanish, "
                f"Psi_i < 0 forces A_i - B_i F0_i Hurwitz with F0_i = (sigma G^T B_i + mu I)^-1 "
                f"G^T (I + sigma A_i), which depends on the data alone. It fails at {len(fail)} of "
                f"{l} vertices: {_ranges(fail)}.")
            rest = [i for i in fail if i not in struct_v]
            if struct_v:
                lines.append(f"    {len([i for i in fail if i in struct_v])} of them are the "
                             f"vertices of step 1 (an uncontrolled mode, eigenvalue 0).")
            if rest:
                common = _common_values(s, rest)
                worst = max(rest, key=lambda i: self.hurwitz_rate[i])
                lines.append(f"    The other {len(rest)} ({_ranges(rest)}) all have "
                             f"{', '.join(common) or 'no common value'}; worst max Re eig "
                             f"{self.hurwitz_rate[worst]:.4g} at vertex {worst} "
                             f"({s.vertex_label(worst)}).")
            change = self._sign_change()
            if change:
                lines.append(f"    {change[2]}.")
        lines.append("What to change:")
        if struct_v:
            common = _common_values(s, struct_v)
            lines.append(f" - move the box off {' and '.join(common) or 'those vertices'} so that "
                         f"e_s enters every vertex model (errata 5 takes v_r in [0.1, 0.2]);")
        change = self._sign_change()
        if change or [i for i in fail if i not in struct_v]:
            where = (f"keep {change[0]} on one side of {change[1]:.4g}, "
                     if change and change[0] else "")
            lines.append(" - keep sigma G^T B_i + mu I nonsingular with one sign of det over the "
                         f"box: use the small-error vertex model (B at e_x = e_y = 0), {where}or "
                         "retune G, sigma, mu;")
        lines.append(" - 'formulation: repaired' (config/synthesis/repaired.yaml) does both and is "
                     "feasible; 'formulation: bounded' adds input bounds.")
        return "\n".join(lines)


def diagnose_theorem1(space: SchedulingSpace, vertex_model: str, params: TheoremOneParameters,
                      solver_status: str = "not solved") -> Theorem1Diagnosis:
    A, B = vertex_matrices(space, vertex_model)
    det, _, rate = multiplier_closed_loops(A, B, params)
    return Theorem1Diagnosis(space, vertex_model, tuple(structural_vertices(A, params)), det,
                             rate, solver_status, params.sigma * params.G.T, params.mu)


# --------------------------------------------------------------------------------------------
# Synthesis
# --------------------------------------------------------------------------------------------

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
    A, B = vertex_matrices(config.space, config.vertex_model)
    unknowns = theorem1_unknowns(config.space.n_vertices, with_S=F_fixed is None)

    def lmis(c):
        if F_fixed is not None:
            c = dict(c, S=c["I"] @ F_fixed)
        return theorem1_blocks(A, B, params, c)

    m = params.margin
    return unknowns, lmis, {"Psi": (-1, m), "lyapunov": (1, m), "P": (1, m)}


def synthesize_theorem1(config: SynthesisConfig, progress: Progress | None = None) -> SynthesisOutcome:
    unknowns, lmis, senses = _theorem1_problem(config)
    run = solve_lmis(unknowns, lmis, senses, config.solver, progress,
                     label=f"Theorem 1 ({config.formulation}, {config.space.n_vertices} vertices): ")
    if run.z is None or is_infeasible_status(run.status):
        diagnosis = diagnose_theorem1(config.space, config.vertex_model, config.parameters,
                                      run.status)
        return Infeasible(config, f"{run.name} reports {run.status}", run, diagnosis)
    cert = unknowns.unpack(run.z)
    F = np.linalg.solve(cert["I"], cert["S"])
    report = verify_theorem1(config.space, config.vertex_model, config.parameters, F, cert)
    if not report.passed:
        diagnosis = diagnose_theorem1(config.space, config.vertex_model, config.parameters,
                                      run.status)
        return Infeasible(config, f"{run.name} returned '{run.status}' but its answer fails the "
                                  f"numpy re-check", run, diagnosis, report)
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
    from dataclasses import replace

    params = config.parameters

    def feasible(rate: float) -> bool:
        trial = replace(config, parameters=replace(params, decay_rate=rate))
        unknowns, lmis, senses = _bounded_problem(trial, trial.parameters)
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
    sub, to_sub = bounded_subspace(config.space)
    unknowns, lmis, senses = _bounded_problem(config, params)
    run = solve_lmis(unknowns, lmis, senses, config.solver, progress,
                     label=f"bounded PDC on the {sub.n_vertices} vertices of "
                           f"({', '.join(sub.names)}): ")
    if run.z is None or is_infeasible_status(run.status):
        if progress:
            progress("synth: searching the largest feasible decay rate ...")
        best = best_decay_rate(config)
        if best is None:
            advice = ("not even plain stability fits: enlarge feedback_bounds, shrink "
                      "initial_error, or narrow the omega_r interval to the trajectory's range "
                      "(errata: the e_c = lower-bound vertex binds)",)
        else:
            advice = (f"decay_rate {params.decay_rate:g} is too fast for these bounds: the "
                      f"largest feasible is about {best:.3g} 1/s. Lower decay_rate, shrink "
                      f"initial_error, or narrow the omega_r interval.",)
        return Infeasible(config, f"{run.name} reports {run.status}", run, advice=advice)
    cert = unknowns.unpack(run.z)
    F_sub = np.linalg.solve(cert["Q"].T, _t(cert["Y"])).swapaxes(-1, -2)  # Y Q^-1
    F = F_sub[to_sub]
    report = verify_bounded(config.space, params, F, cert)
    if not report.passed:
        return Infeasible(config, f"{run.name} returned '{run.status}' but its answer fails the "
                                  f"numpy re-check", run, verification=report)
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
