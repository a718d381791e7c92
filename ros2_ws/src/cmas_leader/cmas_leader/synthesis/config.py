"""The synthesis config: formulations, their given data, the scheduling box, and the YAML file."""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from cmas_leader.qlpv import SIGNALS, SchedulingSpace, SchedulingSpaceError, model_variables

FORMULATIONS = ("paper", "repaired", "bounded")
#: config name -> CVXPY solver name
SOLVERS = {"clarabel": "CLARABEL", "scs": "SCS"}
VERTEX_MODEL = {"paper": "full", "repaired": "small_error", "bounded": "small_error"}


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



def bounded_subspace(space: SchedulingSpace) -> tuple[SchedulingSpace, np.ndarray]:
    """The (omega_r, v_r, e_c) box the bounded design lives on and the full -> sub vertex map."""
    return space.subspace(model_variables("small_error"))

