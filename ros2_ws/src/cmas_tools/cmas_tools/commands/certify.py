"""``cmas certify``: is the leader's run covered by a proof, from its start to its end?

    cmas certify --scenario FILE [--gains GAINS] [--start scenario|behind|heading-off|X,Y,PHI]
                 [--box DX,DY,DPHI] [--horizon S] [--radius M] [--certificate FILE] [--max-pieces N]

For a bounded design's gains on a scenario with a constant-twist reference (a circle), with or
without actuator limits, it proves (``cmas_leader.validated``, outward-rounded interval arithmetic, no solver)
that level sets of the design's V are invariant for the real loop (full bilinear model,
saturation, the 50 Hz zero-order hold) with V falling by a certified fraction every period, and
that every trajectory from the start box (the start pose +- DX, DY, DPHI) enters one within the
horizon (default: the scenario's duration). Then the run is **covered**: its entry time and the
certified time from which the position error stays within ``--radius`` (default 5 cm) are printed.
Otherwise it says which part is not proved and why (simulated starts that do not enter, or starts
that turn different ways, which no horizon can cover).

The certificate goes beside the gain file (``<gains>.certificate.json``, or ``--certificate``)
with the gain file's hash; ``cmas synth --verify GAINS`` re-checks it. Exit codes
(:mod:`cmas_tools.usage`): 0 covered; 1 bad input (scenario, gain file, field); 2 not covered.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_leader.gainfile import GainFile, GainFileError, load_gainfile, verify
from cmas_leader.validated.certificate import (
    FORMAT,
    CertificateCheck,
    CertificateError,
    certificate_path,
    check_matrices,
    horizon_steps,
    level_sets,
    load_certificate,
    loop_of,
    run_record,
    write_certificate,
)
from cmas_leader.validated.coverage import certify_level, cover_run, diagnose, recheck_level
from cmas_leader.validated.invariance import position_bound
from cmas_tools.scenario import ScenarioError, load_scenario
from cmas_tools.starts import start_pose
from cmas_tools.usage import (
    EXIT_NEGATIVE,
    EXIT_OK,
    ArgumentParser,
    UsageError,
    gain_file,
    positive_seconds,
    run_subcommand,
)

EXIT_NOT_COVERED = EXIT_NEGATIVE
#: the level sets tried, largest first, each with the decays per period tried in order
LEVELS = ((5.0, (0.003, 0.002, 0.001)), (1.0, (0.0075, 0.006, 0.004, 0.002)))


def _parser() -> ArgumentParser:
    p = ArgumentParser(prog="cmas certify", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", required=True, help="scenario YAML (its reference, limits, rates, leader)")
    p.add_argument("--gains", type=gain_file, help="a bounded design's gain file (default: the scenario's)")
    p.add_argument("--start", default="scenario", help="scenario | behind | heading-off | X,Y,PHI")
    p.add_argument("--box", default="0,0,0", help="half-widths DX,DY,DPHI of the start box (m, m, rad)")
    p.add_argument("--horizon", type=positive_seconds, help="seconds to enter within (default: the scenario's)")
    p.add_argument("--radius", type=float, default=0.05, help="settling radius of the position error, m")
    p.add_argument("--certificate", help="certificate file (default: beside the gain file)")
    p.add_argument(
        "--max-pieces", type=int, default=20000, help="most parallelepipeds the reach may hold at once (default 20000)"
    )
    return p


def _box(text: str) -> np.ndarray:
    try:
        box = np.array([float(v) for v in text.split(",")])
    except ValueError:
        box = np.zeros(0)
    if box.shape != (3,) or not np.all(np.isfinite(box)) or np.any(box < 0):
        raise UsageError(f"--box: expected three half-widths DX,DY,DPHI >= 0 (m, m, rad), got {text!r}")
    return box


def _design(path: str) -> GainFile:
    gf = load_gainfile(path)
    if gf.formulation != "bounded" or gf.certificate is None:
        raise UsageError(
            f"{path}: formulation: expected a bounded design (its invariant ellipsoid Q), got {gf.formulation}"
        )
    if not verify(gf).passed:
        raise UsageError(f"{path}: certificate: the design's own certificate does not verify (cmas synth --verify)")
    return gf


def _reference_twist(scenario, source: str, horizon: float) -> tuple[float, float, np.ndarray]:
    reference = scenario.trajectory()
    first = reference.sample(0.0)
    for t in np.linspace(0.0, horizon, 64):
        s = reference.sample(float(t))
        if abs(s.v - first.v) > 1e-9 * abs(first.v) or abs(s.omega - first.omega) > 1e-9 * max(abs(first.omega), 1e-9):
            raise UsageError(
                f"{source}: reference: expected a constant twist (a circle or a line) for the proof, "
                f"got v_r, omega_r = ({first.v:g}, {first.omega:g}) at 0 s and ({s.v:g}, {s.omega:g}) at {t:g} s"
            )
    return float(first.v), float(first.omega), first.pose


def _invariance(gf: GainFile, loop_spec: dict, path: Path) -> dict:
    """The certificate's invariance part: reused from ``path`` when it is about these gains and
    this loop and still re-checks, else proved again."""
    if path.is_file():
        try:
            data = load_certificate(path)
        except CertificateError as exc:
            print(f"certify: {exc}; proving it again", file=sys.stderr)
        else:
            matching = CertificateCheck()
            check_matrices(data, gf, matching)
            if data["gains_sha256"] == gf.data["sha256"] and data["loop"] == loop_spec and matching.passed:
                loop = loop_of(data, gf)
                if all(recheck_level(loop, ls, lv["cover"])[0] for ls, lv in zip(level_sets(data), data["levels"])):
                    return data
    data = {"format": FORMAT, "gains": Path(gf.path).name, "gains_sha256": gf.data["sha256"], "loop": loop_spec}
    loop = loop_of(data, gf)
    levels, found = [], []
    for level, decays in LEVELS:
        result = certify_level(loop, gf.certificate["Q"], level, decays)  # type: ignore[index]
        if result is not None:
            found.append(result[0])
            leaves = recheck_level(loop, *result)[2]
            levels.append(
                {
                    "level": level,
                    "decay": result[0].decay,
                    "near_zero_depth": _depth(result[0]),
                    "cover": result[1],
                    "leaves": leaves,
                }
            )
    if not found:
        raise UsageError(f"{gf.path}: no level set of V could be proved invariant for this loop")
    kappa = position_bound(found[0])
    data.update(
        P=found[0].P.tolist(), M=found[0].M.tolist(), position_bound=kappa, levels=levels, runs=[], notes=_NOTES
    )
    return data


_NOTES = [
    "proved for the exact unicycle with the command held over each period (the simulator integrates it by RK4 at 200 Hz, within 1e-11 m)",
    "the law in real arithmetic with the gain file's numbers; the float implementation differs by rounding (about 1e-16 relative)",
    "times are control instants; between instants the position error moves by at most (|v| + v_r) / control rate",
]


def _depth(ls) -> int:
    return int(round(math.log2(ls.half_width / ls.near_zero)))


def command(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    box = _box(args.box)
    if not (args.radius > 0 and math.isfinite(args.radius)):
        raise UsageError(f"--radius: expected a positive number of metres, got {args.radius}")
    if args.max_pieces < 1:
        raise UsageError(f"--max-pieces: expected a positive number, got {args.max_pieces}")
    started = time.perf_counter()
    try:
        scenario = load_scenario(args.scenario)
        gains = (
            str(args.gains)
            if args.gains is not None
            else (str(scenario.leader.gains) if scenario.leader.gains else None)
        )
        if gains is None or (args.gains is None and scenario.leader.controller != "convex"):
            raise UsageError(
                f"{args.scenario}: leader.gains: the leader runs no convex gains to certify (give --gains)"
            )
        gf = _design(gains)
    except (ScenarioError, GainFileError) as exc:
        raise UsageError(str(exc)) from None
    if scenario.beyond_unicycles:  # the proof's loop is the saturated unicycle
        raise UsageError(
            f"{args.scenario}: {scenario.beyond_unicycles}: the certificate's loop is the sampled unicycle with "
            "saturated inputs, which these robots are not; certify the scenario without it (paper-limited)"
        )
    horizon = args.horizon or float(scenario.duration)
    v_r, omega_r, reference_pose = _reference_twist(scenario, args.scenario, horizon)
    limits = ActuatorLimits(scenario.v_max, scenario.omega_max)
    loop_spec = {
        "v_r": v_r,
        "omega_r": omega_r,
        "control_rate": float(scenario.control_rate),
        "v_max": limits.v_max,
        "omega_max": limits.omega_max,
    }
    path = Path(args.certificate) if args.certificate else certificate_path(gains)
    try:
        data = _invariance(gf, loop_spec, path)
    except ValueError as exc:
        raise UsageError(f"{args.scenario}: limits: {exc}") from None
    pose = np.array(start_pose(args.start, scenario), dtype=float)
    return _report(args, scenario, gf, data, path, pose, box, reference_pose, horizon, started)


def _report(args, scenario, gf, data, path, pose, box, reference_pose, horizon, started) -> int:
    loop, levels = loop_of(data, gf), level_sets(data)
    rate = float(data["loop"]["control_rate"])
    steps = horizon_steps(horizon, rate)
    kappa = float(data["position_bound"])
    result = cover_run(loop, levels, kappa, pose, box, reference_pose, steps, args.radius, args.max_pieces)
    reason = result.reason
    if not result.covered:
        reason += "; " + diagnose(loop, max(levels, key=lambda s: s.level), pose, box, reference_pose, steps)
    record = run_record(args.start, pose, box, reference_pose, (horizon, args.radius, args.max_pieces), result, rate)
    record["reason"] = reason
    runs = [
        r for r in data["runs"] if (r["name"], r["start"], r["box"]) != (record["name"], record["start"], record["box"])
    ]
    data["runs"] = runs + [record]
    write_certificate(path, data)
    _print(args, scenario, gf, data, record, result, path, horizon, pose, box, time.perf_counter() - started)
    return EXIT_OK if result.covered else EXIT_NOT_COVERED


def _print(args, scenario, gf, data, record, result, path, horizon, pose, box, seconds) -> None:
    lp = data["loop"]
    print(
        f"cmas certify: {scenario.name}, start {args.start} ({pose[0]:.4g}, {pose[1]:.4g}, {pose[2]:.4g}) "
        f"+- ({box[0]:g}, {box[1]:g}, {box[2]:g}), horizon {horizon:g} s, gains {Path(gf.path).name}"
    )
    print(
        f"  invariant level sets of V (full bilinear model, |v| <= {lp['v_max'] or 'unlimited'}, "
        f"|omega| <= {lp['omega_max'] or 'unlimited'}, "
        f"{lp['control_rate']:g} Hz hold, v_r = {lp['v_r']:g}, omega_r = {lp['omega_r']:g}):"
    )
    for level in data["levels"]:
        print(
            f"    S_{level['level']:g}: V falls by at least {100 * level['decay']:.2f} % per period ({sum(level['leaves'].values())} leaves)"
        )
    print(
        f"  reach: validated enclosures of every trajectory from the box (pieces held at once, at most: {result.pieces_max})"
    )
    for level, t in record["entry"].items():
        print(
            f"  reach into S_{level}: "
            + (f"every trajectory from the box by {t:.2f} s" if t is not None else "not proved")
        )
    if result.covered:
        print(f"  settling: position error within {args.radius:g} m from {record['settling']:.2f} s on (certified)")
        print(f"COVERED from start to end ({seconds:.1f} s; certificate {path})")
    else:
        print(f"  why: {record['reason']}")
        print(f"NOT COVERED ({seconds:.1f} s; certificate {path})")


def main(argv: Sequence[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("certify", command, argv)


if __name__ == "__main__":
    sys.exit(main())
