"""Gain files: the vertex gains F_i with the certificate that proves them (ROS-free).

A gain file is human-readable JSON:

``format``                 ``cmas-gains/1``
``formulation``            ``paper`` | ``repaired`` | ``bounded``
``certified``              true only when the file carries a certificate that verifies
``scheduling_variables``   zeta's names in order; ``bounds`` their [lower, upper] pairs
``vertex_order``           how vertex i maps to the box corners (see ``cmas_leader.qlpv``)
``vertex_model``           ``full`` (eq. 17) or ``small_error`` (B at e_x = e_y = 0)
``parameters``             the formulation's given data (G, mu, phi, sigma, margin / bounds ...)
``F``                      l x 2 x 3 nested lists, vertex order; u_b = -sum rho_i F_i e
``certificate``            every LMI unknown (N, O, K, I, X, S, P or Q, Y), or null
``solver``                 name, status, solve and wall time, or null
``verification``           the numpy re-check made when the file was written
``source``, ``notes``      where the gains come from, caveats
``sha256``                 over the canonical JSON of everything else

``load_gains`` refuses a file whose hash, shapes, types or bounds do not hold, with a
``GainFileError`` naming the file and the field; ``verify`` re-runs the numpy checks from the
stored certificate.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cmas_common.atomic import write_text_atomic
from cmas_common.fields import FieldError, Fields, field_error, read_json
from cmas_leader.qlpv import SchedulingSpace, SchedulingSpaceError, vertex_matrices
from cmas_leader.synthesis.config import (
    FORMULATIONS,
    OPTIONAL_PARAMETER_KEYS,
    PARAMETER_KEYS,
    VERTEX_MODEL,
    BoundedParameters,
    SynthesisConfig,
    TheoremOneParameters,
    bounded_subspace,
    parameters_from_fields,
)
from cmas_leader.synthesis.diagnose import multiplier_closed_loops
from cmas_leader.synthesis.verify import Check, VerificationReport, negative_check, verify_certificate

if TYPE_CHECKING:
    from cmas_leader.synthesis.solve import Certified

FORMAT = "cmas-gains/1"
KEYS = (
    "format",
    "formulation",
    "certified",
    "scheduling_variables",
    "bounds",
    "vertex_order",
    "vertex_model",
    "parameters",
    "F",
    "certificate",
    "solver",
    "verification",
    "source",
    "notes",
    "sha256",
)
CERTIFICATE_SHAPES = {
    "theorem1": {"N": (3, 3), "O": (3, 3), "K": (2, 3), "I": (2, 2), "X": (3, 3), "S": ("l", 2, 3), "P": ("l", 3, 3)},
    "bounded": {"Q": (3, 3), "Y": ("m", 2, 3)},
}


class GainFileError(FieldError):
    """A gain file that cannot be trusted or used; names the file and the field."""


@dataclass(frozen=True)
class GainSet:
    """What the convex controller needs: gains F (l, 2, 3) on a scheduling box (p, 2)."""

    formulation: str
    names: tuple[str, ...]
    bounds: np.ndarray
    F: np.ndarray
    certified: bool
    source: str = "<memory>"

    def __post_init__(self) -> None:
        space = self.space  # validates names and bounds
        F = np.array(self.F, dtype=float)
        if F.shape != (space.n_vertices, 2, 3):
            raise ValueError(
                f"F must have shape ({space.n_vertices}, 2, 3) for {space.p} scheduling variables, got {F.shape}"
            )
        if not np.all(np.isfinite(F)):
            raise ValueError("F has non-finite entries")
        F.setflags(write=False)
        object.__setattr__(self, "F", F)

    @property
    def space(self) -> SchedulingSpace:
        return SchedulingSpace(tuple(self.names), np.asarray(self.bounds, dtype=float))


def vertex_order_text(space: SchedulingSpace) -> str:
    return (
        f"vertex i = 0..{space.n_vertices - 1} read as {space.p} bits, "
        f"{space.names[0]} the most significant, {space.names[-1]} the least; bit 0 takes "
        f"the lower bound (membership eta0 = (upper - zeta)/(upper - lower)), bit 1 the "
        f"upper bound (eta1 = 1 - eta0); rho_i is the product of one eta per variable"
    )


# --------------------------------------------------------------------------------------------
# Canonical form, hash, atomic write
# --------------------------------------------------------------------------------------------


def _canonical(data: Mapping) -> str:
    body = {k: v for k, v in data.items() if k != "sha256"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def content_hash(data: Mapping) -> str:
    """sha256 over the canonical JSON of everything but the hash."""
    return hashlib.sha256(_canonical(data).encode("ascii")).hexdigest()


def _is_flat(value: Any) -> bool:
    return isinstance(value, list) and all(not isinstance(v, (list, dict)) for v in value)


def _readable(value: Any, indent: int = 0) -> str:
    """JSON with innermost lists (matrix rows) on one line."""
    pad, inner = " " * indent, " " * (indent + 2)
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_readable(v, indent + 2)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(value, list) and value and not _is_flat(value):
        items = [f"{inner}{_readable(v, indent + 2)}" for v in value]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    return json.dumps(value, allow_nan=False)


def write_gainfile(path: str | Path, data: Mapping) -> dict:
    """Hash ``data``, write it atomically (temp file + os.replace); returns what was written."""
    body = {k: data[k] for k in KEYS if k != "sha256"}
    body["sha256"] = content_hash(body)
    write_text_atomic(path, _readable(body) + "\n")
    return body


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def gainfile_data(outcome: Certified, source: str) -> dict:
    """The gain-file content of a certified synthesis."""
    config = outcome.config
    space = config.space
    return {
        "format": FORMAT,
        "formulation": config.formulation,
        "certified": outcome.verification.passed,
        "scheduling_variables": list(space.names),
        "bounds": space.bounds.tolist(),
        "vertex_order": vertex_order_text(space),
        "vertex_model": config.vertex_model,
        "parameters": config.parameters.to_dict(),
        "F": outcome.F.tolist(),
        "certificate": _jsonable(outcome.certificate),
        "solver": outcome.solver.to_dict(),
        "verification": outcome.verification.to_dict(),
        "source": source,
        "notes": list(outcome.verification.notes),
    }


# --------------------------------------------------------------------------------------------
# Load and validate
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GainFile:
    """A loaded, validated gain file."""

    path: str
    data: dict
    space: SchedulingSpace
    parameters: TheoremOneParameters | BoundedParameters
    F: np.ndarray
    certificate: dict[str, np.ndarray] | None

    @property
    def formulation(self) -> str:
        return self.data["formulation"]

    @property
    def certified(self) -> bool:
        return bool(self.data["certified"])

    def gain_set(self) -> GainSet:
        return GainSet(self.formulation, self.space.names, self.space.bounds, self.F, self.certified, self.path)


def parse_gainfile(data: Any, source: str = "<memory>") -> GainFile:
    """Validate parsed gain-file JSON (keys, types, shapes, bounds, hash)."""
    fields = Fields(source, "", data, allowed=KEYS, required=KEYS, error=GainFileError)
    fields.text("format", choices=(FORMAT,))
    stored = fields.text("sha256")
    bad = _non_finite(data, "")
    if bad is not None:  # JSON has no NaN or Infinity (json.loads takes them): no hash either
        name, value = bad
        fields.fail(name, f"expected a finite number, got {value!r} (a gain file holds finite numbers only)")
    expected = content_hash(data)
    if stored != expected:
        fields.fail(
            "sha256",
            f"hash mismatch: the content was changed after it was written (file says "
            f"{stored[:16]}..., content hashes to {expected[:16]}...)",
        )
    formulation = fields.text("formulation", choices=FORMULATIONS)
    certified = fields.boolean("certified")
    names = fields.strings("scheduling_variables", nonempty=True)
    bounds = fields.array("bounds", (len(names), 2))
    try:
        space = SchedulingSpace(tuple(names), bounds)
    except SchedulingSpaceError as exc:
        fields.fail("bounds", str(exc))
    if data["vertex_model"] != VERTEX_MODEL[formulation]:
        fields.fail(
            "vertex_model",
            f"the {formulation} formulation uses {VERTEX_MODEL[formulation]!r}, got {data['vertex_model']!r}",
        )
    if data["vertex_order"] != vertex_order_text(space):
        fields.fail("vertex_order", "does not describe this library's vertex order for these scheduling variables")
    keys = PARAMETER_KEYS[formulation]
    allowed = keys + OPTIONAL_PARAMETER_KEYS[formulation]
    params = parameters_from_fields(fields.mapping("parameters", allowed=allowed, required=keys), formulation)
    F = fields.array("F", (space.n_vertices, 2, 3))
    certificate = None
    if data["certificate"] is not None:
        kind = "bounded" if formulation == "bounded" else "theorem1"
        shapes = CERTIFICATE_SHAPES[kind]
        stored_certificate = fields.mapping("certificate", allowed=shapes, required=shapes)
        sizes = {"l": space.n_vertices}
        if kind == "bounded":
            sizes["m"] = bounded_subspace(space)[0].n_vertices
        certificate = {
            k: stored_certificate.array(k, tuple(d if isinstance(d, int) else sizes[d] for d in shape))
            for k, shape in shapes.items()
        }
    if certified and certificate is None:
        fields.fail("certified", "true, but the file carries no certificate")
    fields.text("source")
    fields.strings("notes")
    for key in ("solver", "verification"):
        if data[key] is not None:
            fields.mapping(key)
    return GainFile(source, data, space, params, F, certificate)


def _non_finite(value: Any, name: str) -> tuple[str, float] | None:
    """The field name and value of the first NaN or infinity in parsed JSON ``value``, or None."""
    if isinstance(value, float) and not np.isfinite(value):
        return name, value
    if isinstance(value, Mapping):
        items: Any = ((f"{name}.{key}" if name else str(key), item) for key, item in value.items())
    elif isinstance(value, list):
        items = ((f"{name}[{k}]", item) for k, item in enumerate(value))
    else:
        return None
    for inner_name, item in items:
        found = _non_finite(item, inner_name)
        if found is not None:
            return found
    return None


def load_gainfile(path: str | Path) -> GainFile:
    """Read and validate a gain file; every failure is a GainFileError naming file and field."""
    return parse_gainfile(read_json(path, GainFileError), str(path))


def load_gains(path: str | Path, expected_bounds: np.ndarray | None = None) -> GainSet:
    """The GainSet of a validated gain file; ``expected_bounds`` (p, 2), if given, must match."""
    gf = load_gainfile(path)
    if expected_bounds is not None:
        expected = np.asarray(expected_bounds, dtype=float)
        if expected.shape != gf.space.bounds.shape or not np.allclose(expected, gf.space.bounds, rtol=0, atol=1e-12):
            raise field_error(
                GainFileError,
                str(path),
                "bounds",
                f"{gf.space.bounds.tolist()} do not match the expected {expected.tolist()}",
            )
    return gf.gain_set()


# --------------------------------------------------------------------------------------------
# Verify
# --------------------------------------------------------------------------------------------


def _uncertified_report(gf: GainFile) -> VerificationReport:
    """Facts about gains that come without a certificate (e.g. the paper's Appendix). For Theorem 1
    gains this solves the LMIs with F fixed: it imports CVXPY (about 0.6 s), here and not at module
    top, so that loading a gain file, or verifying a certified one, never does."""
    from cmas_leader.synthesis.solve import theorem1_with_fixed_gains  # noqa: PLC0415 (CVXPY, see above)

    A, B = vertex_matrices(gf.space, VERTEX_MODEL[gf.formulation])
    rates = np.linalg.eigvals(A - B @ gf.F).real.max(axis=1)
    labels = [str(i) for i in range(gf.space.n_vertices)]
    checks = [negative_check("frozen vertex closed loops A_i - B_i F_i, max Re eig", rates, labels)]
    notes = [f"no certificate in this file ({gf.data['source']}): nothing here proves stability"]
    n_unstable = int((rates >= 0).sum())
    notes.append(
        f"{n_unstable} of {len(rates)} frozen vertex closed loops A_i - B_i F_i are "
        f"unstable (max Re eig {rates.max():.4g} at vertex {int(rates.argmax())}); "
        f"Psi_i < 0 implies A_i - B_i F_i Hurwitz (restrict Psi_i to de/dt = A_i e + "
        f"B_i u, u = -F_i e, where both multiplier terms vanish), so these gains admit "
        f"no Theorem 1 certificate"
    )
    params = gf.parameters
    if isinstance(params, TheoremOneParameters):
        near = np.abs(gf.F - params.G.T / params.mu).max()
        notes.append(
            f"the gains sit within {near:.3g} of G^T/mu (max |F_i - G^T/mu|): close to "
            f"the multiplier's own ratio, not the look of a solution of the LMIs"
        )
        config = SynthesisConfig(gf.formulation, gf.space, params, "clarabel", gf.path)
        run = theorem1_with_fixed_gains(config, gf.F)
        notes.append(
            f"Theorem 1 with F fixed to these gains (S_i = I F_i; unknowns N, O, K, I, "
            f"X, P_i): {run.name} reports {run.status}"
        )
        A2, B2 = vertex_matrices(gf.space, "full")
        _, _, f0 = multiplier_closed_loops(A2, B2, params)
        notes.append(
            f"for any F, Theorem 1 on this data fails its necessary condition at "
            f"{int((~(f0 < 0)).sum())} of {len(f0)} vertices (run the paper "
            f"formulation for the diagnosis)"
        )
    return VerificationReport(False, tuple(checks), tuple(notes))


def verify(path_or_data: str | Path | Mapping | GainFile) -> VerificationReport:
    """Re-run the numpy checks of a gain file from its stored certificate.

    A file without a certificate gets an uncertified report saying why it proves nothing; for
    Theorem 1 gains that report runs one solve (CVXPY). The leader node never asks for it.
    """
    if isinstance(path_or_data, GainFile):
        gf = path_or_data
    elif isinstance(path_or_data, Mapping):
        gf = parse_gainfile(dict(path_or_data))
    else:
        gf = load_gainfile(path_or_data)
    if gf.certificate is None:
        return _uncertified_report(gf)
    try:
        with np.errstate(all="ignore"):  # numbers too large to check give inf/nan: the check fails, below
            report = verify_certificate(gf.formulation, gf.space, gf.parameters, gf.F, gf.certificate)
    except np.linalg.LinAlgError as exc:
        largest = max(float(np.abs(gf.F).max()), *(float(np.abs(v).max()) for v in gf.certificate.values()))
        check = Check("numpy re-check of the stored certificate", "computable", (float("nan"),), (False,))
        note = f"the certificate's blocks cannot be checked ({exc}; its largest entry is {largest:.3g})"
        return VerificationReport(gf.certified, (check,), (note,))
    if report.passed != gf.certified:
        extra = (f"the file says certified={gf.certified}, the re-check says {report.passed}",)
        return VerificationReport(report.certified and gf.certified, report.checks, report.notes + extra)
    return report


__all__ = [
    "GainFileError",
    "GainSet",
    "GainFile",
    "load_gains",
    "load_gainfile",
    "parse_gainfile",
    "write_gainfile",
    "gainfile_data",
    "verify",
    "content_hash",
]
