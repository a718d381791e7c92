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

Modules: ``config`` (the YAML config and its dataclasses), ``lmis`` (the LMIs as numpy functions,
their affine maps), ``solve`` (CVXPY and the synthesize functions), ``verify`` (the numpy re-check),
``diagnose`` (why Theorem 1 is infeasible, from the data alone). Only ``solve`` imports CVXPY: its
names are loaded on first use, so loading a gain file or verifying its certificate never
imports a solver.
"""

from __future__ import annotations

import importlib
from typing import Any

from cmas_leader.synthesis.config import (
    FORMULATIONS,
    MAXIMIZE,
    OPTIONAL_PARAMETER_KEYS,
    PARAMETER_KEYS,
    SOLVERS,
    VERTEX_MODEL,
    BoundedParameters,
    ConfigError,
    EffortBound,
    SynthesisConfig,
    TheoremOneParameters,
    bounded_subspace,
    config_from_mapping,
    load_config,
    parameters_from_fields,
    parse_space,
)
from cmas_leader.synthesis.diagnose import (
    Theorem1Diagnosis,
    diagnose_theorem1,
    multiplier_closed_loops,
    structural_vertices,
)
from cmas_leader.synthesis.lmis import (
    Unknowns,
    affine_maps,
    initial_error_corners,
    pdc_blocks,
    pdc_pairs,
    pdc_unknowns,
    theorem1_blocks,
    theorem1_decay_part,
    theorem1_unknowns,
)
from cmas_leader.synthesis.verify import (
    CONSISTENCY_TOL,
    RATE_CHECK,
    Check,
    VerificationReport,
    bound_check,
    certified_decay_rate,
    definiteness_check,
    negative_check,
    theorem1_certified_rates,
    verify_bounded,
    verify_certificate,
    verify_theorem1,
)

#: names of ``solve`` (which imports CVXPY), imported on first access by ``__getattr__``
_SOLVE_NAMES = (
    "SPEC_SLACK",
    "Certified",
    "Infeasible",
    "SolverRun",
    "SynthesisOutcome",
    "RATE_TOLERANCE",
    "SWEEPABLE",
    "best_decay_rate",
    "certified_rate_of",
    "maximize_decay_rate",
    "synthesize_family",
    "with_decay_rate",
    "with_parameter",
    "is_infeasible_status",
    "solve_lmis",
    "synthesize",
    "synthesize_bounded",
    "synthesize_theorem1",
    "theorem1_with_fixed_gains",
)


def __getattr__(name: str) -> Any:
    """The names of ``solve``, imported on first use (PEP 562) so that CVXPY loads only for a solve."""
    if name in _SOLVE_NAMES:
        return getattr(importlib.import_module("cmas_leader.synthesis.solve"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "CONSISTENCY_TOL",
    "FORMULATIONS",
    "MAXIMIZE",
    "OPTIONAL_PARAMETER_KEYS",
    "RATE_CHECK",
    "PARAMETER_KEYS",
    "SOLVERS",
    "VERTEX_MODEL",
    "BoundedParameters",
    "Check",
    "ConfigError",
    "EffortBound",
    "SynthesisConfig",
    "Theorem1Diagnosis",
    "TheoremOneParameters",
    "Unknowns",
    "VerificationReport",
    "affine_maps",
    "bound_check",
    "bounded_subspace",
    "certified_decay_rate",
    "config_from_mapping",
    "definiteness_check",
    "diagnose_theorem1",
    "initial_error_corners",
    "load_config",
    "multiplier_closed_loops",
    "negative_check",
    "parameters_from_fields",
    "parse_space",
    "pdc_blocks",
    "pdc_pairs",
    "pdc_unknowns",
    "structural_vertices",
    "theorem1_blocks",
    "theorem1_certified_rates",
    "theorem1_decay_part",
    "theorem1_unknowns",
    "verify_bounded",
    "verify_certificate",
    "verify_theorem1",
    *_SOLVE_NAMES,
]
