"""The run certificate beside a gain file: ``<gains>.certificate.json`` (ROS-free).

``format``          ``cmas-certificate/1``
``gains``           the gain file's name; ``gains_sha256`` its sha256 field (the certificate is
                    about those gains and no others)
``loop``            the loop proved: reference twist ``v_r``, ``omega_r``, ``control_rate`` (Hz),
                    actuator limits ``v_max``, ``omega_max``
``P``, ``M``        V(s) = s^T P s; the cover's coordinates s = M z (P ~ Q^-1, M M^T ~ Q, checked)
``position_bound``  kappa: e_x^2 + e_y^2 <= kappa V, proved
``levels``          per certified level set: ``level`` c, ``decay`` gamma, ``near_zero_depth``,
                    ``cover`` (the octree's split flags) and its leaf counts
``runs``            per run certified (scenario, start, box, horizon): covered, the entry and
                    settling times, why not
``notes``, ``sha256``

:func:`verify_certificate` re-checks all of it: the hash, the gain file's hash, P and M against
the gain file's Q, every level's cover (without search), and every run by running its reach
again; a claim that differs is a failure.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.atomic import write_text_atomic
from cmas_common.fields import FieldError, Fields, read_json
from cmas_leader.gainfile import GainFile, content_hash
from cmas_leader.validated.coverage import cover_run, recheck_level
from cmas_leader.validated.invariance import LevelSet, position_bound
from cmas_leader.validated.sampled_loop import SampledLoop, sampled_loop

FORMAT = "cmas-certificate/1"
KEYS = ("format", "gains", "gains_sha256", "loop", "P", "M", "position_bound", "levels", "runs", "notes", "sha256")
LOOP_KEYS = ("v_r", "omega_r", "control_rate", "v_max", "omega_max")
LEVEL_KEYS = ("level", "decay", "near_zero_depth", "cover", "leaves")
RUN_KEYS = (
    "name",
    "start",
    "box",
    "reference_pose",
    "horizon",
    "radius",
    "max_pieces",
    "covered",
    "entry",
    "settling",
    "reason",
)

__all__ = ["CertificateError", "certificate_path", "write_certificate", "load_certificate", "verify_certificate"]


class CertificateError(FieldError):
    """A certificate file that cannot be read or trusted; names the file and the field."""


def certificate_path(gains: str | Path) -> Path:
    """``gains/bounded.json`` -> ``gains/bounded.certificate.json``."""
    path = Path(gains)
    return path.with_name(path.stem + ".certificate.json")


def write_certificate(path: str | Path, data: Mapping) -> dict:
    body = {k: data[k] for k in KEYS if k != "sha256"}
    body["sha256"] = content_hash(body)
    write_text_atomic(path, json.dumps(body, indent=1, allow_nan=False) + "\n")
    return body


def load_certificate(path: str | Path) -> dict:
    """The parsed certificate, its keys and hash checked (CertificateError naming the field)."""
    source = str(path)
    data = read_json(path, CertificateError)
    fields = Fields(source, "", data, allowed=KEYS, required=KEYS, error=CertificateError)
    fields.text("format", choices=(FORMAT,))
    if fields.text("sha256") != content_hash(data):
        fields.fail("sha256", "hash mismatch: the certificate was changed after it was written")
    loop = fields.mapping("loop", allowed=LOOP_KEYS, required=LOOP_KEYS)
    for key in ("v_r", "omega_r", "control_rate"):
        loop.number(key)
    for key in ("v_max", "omega_max"):
        loop.number(key, allow_none=True, positive=True)
    fields.array("P", (3, 3))
    fields.array("M", (3, 3))
    fields.number("position_bound", positive=True)
    for level in fields.mappings("levels", allowed=LEVEL_KEYS, required=LEVEL_KEYS):
        level.number("level", positive=True)
        level.number("decay", nonnegative=True, maximum=1.0)
        level.integer("near_zero_depth", minimum=0, maximum=20)
        level.text("cover")
    for run in fields.mappings("runs", allowed=RUN_KEYS, required=RUN_KEYS):
        run.text("name")
        run.pose("start")
        run.array("box", (3,))
        run.number("horizon", positive=True)
        run.number("radius", positive=True)
        run.integer("max_pieces", minimum=1)
        run.array("reference_pose", (3,))
        run.boolean("covered")
    return data


@dataclass
class CertificateCheck:
    """What re-checking a certificate found: ``passed`` and one line per check."""

    passed: bool = True
    lines: list[str] = field(default_factory=list)

    def add(self, ok: bool, text: str) -> None:
        self.passed &= bool(ok)
        self.lines.append(f"  [{'ok' if ok else 'FAIL'}] {text}")

    def render(self) -> str:
        return "\n".join(self.lines)


def loop_of(data: Mapping, gf: GainFile) -> SampledLoop:
    loop = data["loop"]
    limits = ActuatorLimits(loop["v_max"], loop["omega_max"])
    return sampled_loop(gf.gain_set(), loop["v_r"], loop["omega_r"], loop["control_rate"], limits)


def level_sets(data: Mapping) -> list[LevelSet]:
    """The stored levels as LevelSets (P, M of the certificate; R as ``level_set`` sets it)."""
    P, M = np.array(data["P"], dtype=float), np.array(data["M"], dtype=float)
    out = []
    for level in data["levels"]:
        c = float(level["level"])
        half_width = float(np.ceil(np.sqrt(c) * 1.01 * 128.0) / 128.0)
        out.append(
            LevelSet(P, M, c, float(level["decay"]), half_width, half_width / 2 ** int(level["near_zero_depth"]))
        )
    return out


def check_matrices(data: Mapping, gf: GainFile, check: CertificateCheck) -> None:
    """The certificate's V is the gain file's: P = Q^-1 and M M^T = Q (to rounding)."""
    Q = gf.certificate["Q"] if gf.certificate is not None and "Q" in gf.certificate else None
    if Q is None:
        check.add(False, "the gain file carries no invariant ellipsoid Q (a bounded design's certificate)")
        return
    P, M = np.array(data["P"]), np.array(data["M"])
    check.add(bool(np.abs(P @ Q - np.eye(3)).max() < 1e-9 and np.array_equal(P, P.T)), "P = Q^-1 (symmetric, to 1e-9)")
    check.add(bool(np.abs(M @ M.T - Q).max() < 1e-12 * np.abs(Q).max() * 10), "M M^T = Q (to 1e-11 of Q)")


def _check_runs(data: Mapping, loop: SampledLoop, levels: list[LevelSet], check: CertificateCheck) -> None:
    kappa = float(data["position_bound"])
    rate = float(data["loop"]["control_rate"])
    for run in data["runs"]:
        start, box = np.array(run["start"], dtype=float), np.array(run["box"], dtype=float)
        steps = horizon_steps(float(run["horizon"]), rate)
        ref_pose = np.array(run["reference_pose"], dtype=float)
        budget = int(run["max_pieces"])
        result = cover_run(loop, levels, kappa, start, box, ref_pose, steps, float(run["radius"]), budget)
        limits = (float(run["horizon"]), float(run["radius"]), budget)
        claimed = run_record(run["name"], start, box, ref_pose, limits, result, rate)
        same = all(claimed[k] == run[k] for k in ("covered", "entry", "settling"))
        check.add(same, f"run {run['name']}: its reach, run again, says covered={result.covered} as stored")


def horizon_steps(horizon: float, rate: float) -> int:
    """The control periods within ``horizon`` seconds (as the offline simulation counts them)."""
    return int(math.floor(horizon * rate + 1e-9))


def run_record(name, start, box, reference_pose, limits, result, rate) -> dict:
    """A run as the certificate stores it (times in s, at the control instants); ``limits``:
    (horizon s, settling radius m, most pieces)."""
    horizon, radius, max_pieces = limits
    return {
        "name": name,
        "start": [float(v) for v in start],
        "box": [float(v) for v in box],
        "reference_pose": [float(v) for v in reference_pose],
        "horizon": float(horizon),
        "radius": float(radius),
        "max_pieces": int(max_pieces),
        "covered": bool(result.covered),
        "entry": {f"{level:g}": (None if k is None else k / rate) for level, k in sorted(result.entry.items())},
        "settling": None if result.settling is None else result.settling / rate,
        "reason": result.reason,
    }


def verify_certificate(path: str | Path, gf: GainFile) -> CertificateCheck:
    """Re-check a certificate against its gain file (module docstring). CertificateError for a file
    that cannot be read or whose hash does not hold."""
    data = load_certificate(path)
    check = CertificateCheck()
    check.add(data["gains_sha256"] == gf.data["sha256"], f"about these gains ({Path(gf.path).name}'s sha256)")
    check_matrices(data, gf, check)
    if not check.passed:
        return check
    try:
        loop = loop_of(data, gf)
    except ValueError as exc:
        check.add(False, f"the loop cannot be built: {exc}")
        return check
    levels = level_sets(data)
    kappa = position_bound(levels[0]) if levels else None
    check.add(
        kappa is not None and kappa <= float(data["position_bound"]), f"e_x^2 + e_y^2 <= {data['position_bound']:.6g} V"
    )
    for ls, stored in zip(levels, data["levels"]):
        holds, reason, leaves = recheck_level(loop, ls, stored["cover"])
        text = f"S_{ls.level:g} invariant, V falls by {ls.decay:g} per period: cover of {sum(leaves.values())} leaves"
        check.add(holds and leaves == stored["leaves"], text + ("" if holds else f" ({reason})"))
    if check.passed:
        _check_runs(data, loop, levels, check)
    return check
