"""The synthesis config: formulations, their given data, the scheduling box, and the YAML file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cmas_common.fields import FieldError, Fields, read_yaml
from cmas_leader.qlpv import SIGNALS, SchedulingSpace, SchedulingSpaceError, model_variables

FORMULATIONS = ("paper", "repaired", "bounded")
#: config name -> CVXPY solver name
SOLVERS = {"clarabel": "CLARABEL", "scs": "SCS"}
VERTEX_MODEL = {"paper": "full", "repaired": "small_error", "bounded": "small_error"}


class ConfigError(FieldError):
    """A synthesis config that cannot be used; names the file and the field."""


@dataclass(frozen=True)
class EffortBound:
    """A guaranteed cost on the control effort: the integral of |u_b|^2 = v_b^2 + omega_b^2 over
    the whole future is at most ``energy`` from every initial error in the box of half-widths
    ``initial_error`` (of [e_x, e_y, e_s])."""

    energy: float
    initial_error: np.ndarray

    def to_dict(self) -> dict:
        return {"energy": self.energy, "initial_error": dict(zip(("e_x", "e_y", "e_s"), self.initial_error.tolist()))}


@dataclass(frozen=True)
class TheoremOneParameters:
    """The given data of Theorem 1: G (3x2), mu, phi (bound on |d rho/dt|), sigma; and the
    strictness margin (the LMIs are homogeneous, so margin 1 is as good as any).

    Performance (the repaired formulation only; both optional): ``decay_rate`` alpha adds
    2 alpha P_i to Psi_i's (1,1) block, i.e. dV/dt <= -2 alpha V; ``effort`` adds |u|^2 to the
    quadratic form (Psi_i + diag(0, 0, I) < 0, so dV/dt + |u_b|^2 < 0) and bounds V at the
    corners of the initial-error box by the energy: the integral of |u_b|^2 is at most it. With
    ``effort`` the LMIs are no longer homogeneous, and ``margin`` is then a real tightening.
    """

    G: np.ndarray
    mu: float
    phi: float
    sigma: float
    margin: float
    decay_rate: float = 0.0
    effort: EffortBound | None = None

    def to_dict(self) -> dict:
        d: dict[str, Any] = {
            "G": self.G.tolist(),
            "mu": self.mu,
            "phi": self.phi,
            "sigma": self.sigma,
            "margin": self.margin,
        }
        if self.decay_rate > 0:  # written only when set: files written before the option stay as they were
            d["decay_rate"] = self.decay_rate
        if self.effort is not None:
            d["effort"] = self.effort.to_dict()
        return d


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
    #: "decay_rate": find the largest certified decay rate by bisection (the config's decay_rate
    #: is where the search starts); None: solve for the config's decay rate as given
    maximize: str | None = None

    @property
    def vertex_model(self) -> str:
        return VERTEX_MODEL[self.formulation]


_COMMON_KEYS = ("formulation", "scheduling", "solver")
PARAMETER_KEYS = {
    "paper": ("G", "mu", "phi", "sigma", "margin"),
    "repaired": ("G", "mu", "phi", "sigma", "margin"),
    "bounded": ("feedback_bounds", "initial_error", "decay_rate", "robot_limits"),
}
#: parameters a formulation may have besides PARAMETER_KEYS (performance options)
OPTIONAL_PARAMETER_KEYS = {"paper": (), "repaired": ("decay_rate", "effort"), "bounded": ()}
#: what ``maximize`` may name, per formulation
MAXIMIZE = {"paper": (), "repaired": ("decay_rate",), "bounded": ("decay_rate",)}


def parse_space(fields: Fields, key: str = "scheduling") -> SchedulingSpace:
    """The ``{variable: [lower, upper]}`` mapping at ``key`` (in zeta order) as a SchedulingSpace."""
    box = fields.mapping(key)
    if not box.data:
        fields.fail(key, "expected a mapping of scheduling variable -> [lower, upper] in zeta order")
    names, bounds = [], []
    for name in box.data:
        if name not in SIGNALS:
            box.unknown(name, SIGNALS, kind="scheduling variable")
        lo, hi = box.array(name, (2,))
        if not lo < hi:
            box.fail(name, f"lower bound {lo:g} must be < upper bound {hi:g}")
        names.append(str(name))
        bounds.append([lo, hi])
    try:
        return SchedulingSpace(tuple(names), np.array(bounds))
    except SchedulingSpaceError as exc:
        fields.fail(key, str(exc))


def parameters_from_fields(fields: Fields, formulation: str) -> TheoremOneParameters | BoundedParameters:
    """The formulation's given data (the keys of PARAMETER_KEYS) read from ``fields``."""
    if formulation == "bounded":
        params = BoundedParameters(
            feedback_bounds=fields.named_numbers("feedback_bounds", ("v_b", "omega_b"), positive=True),
            initial_error=fields.named_numbers("initial_error", ("e_x", "e_y", "e_s"), positive=True),
            decay_rate=fields.number("decay_rate", positive=True),
            robot_limits=fields.named_numbers("robot_limits", ("v", "omega"), positive=True),
        )
        if params.initial_error[2] > 1.0:
            fields.fail("initial_error.e_s", "e_s = sin(heading error) is at most 1")
        return params
    effort = None
    if formulation in ("repaired",) and "effort" in fields:
        section = fields.mapping("effort", allowed=("energy", "initial_error"), required=("energy", "initial_error"))
        effort = EffortBound(
            energy=section.number("energy", positive=True),
            initial_error=section.named_numbers("initial_error", ("e_x", "e_y", "e_s"), positive=True),
        )
        if effort.initial_error[2] > 1.0:
            section.fail("initial_error.e_s", "e_s = sin(heading error) is at most 1")
    optional = formulation in ("repaired",)
    return TheoremOneParameters(
        G=fields.array("G", (3, 2)),
        mu=fields.number("mu"),
        phi=fields.number("phi", nonnegative=True),
        sigma=fields.number("sigma"),
        margin=fields.number("margin", positive=True),
        decay_rate=fields.number("decay_rate", 0.0, nonnegative=True) if optional else 0.0,
        effort=effort,
    )


def config_from_mapping(data: Any, source: str = "<config>") -> SynthesisConfig:
    """Validate a parsed config (strict keys, shapes, ranges) into a SynthesisConfig; every key is
    required (no parameter takes a default)."""
    fields = Fields(source, "", data, error=ConfigError)
    formulation = fields.text("formulation", None, choices=FORMULATIONS)
    keys = _COMMON_KEYS + PARAMETER_KEYS[formulation]
    optional = OPTIONAL_PARAMETER_KEYS[formulation] + (("maximize",) if MAXIMIZE[formulation] else ())
    fields.expect_keys(keys + optional, required=keys)
    solver = fields.text("solver", choices=tuple(SOLVERS))
    maximize = fields.text("maximize", None, choices=MAXIMIZE[formulation]) if "maximize" in fields else None
    space = parse_space(fields)
    missing = [n for n in model_variables(VERTEX_MODEL[formulation]) if n not in space.names]
    if missing:
        fields.fail("scheduling", f"the {formulation} formulation needs the scheduling variables {', '.join(missing)}")
    return SynthesisConfig(formulation, space, parameters_from_fields(fields, formulation), solver, source, maximize)


def load_config(path: str | Path) -> SynthesisConfig:
    """Read and validate a YAML synthesis config; errors are ConfigError naming file and field."""
    return config_from_mapping(read_yaml(path, ConfigError), str(path))


def bounded_subspace(space: SchedulingSpace) -> tuple[SchedulingSpace, np.ndarray]:
    """The (omega_r, v_r, e_c) box the bounded design lives on and the full -> sub vertex map."""
    return space.subspace(model_variables("small_error"))
