"""``cmas synth``: synthesize certified gain files, or verify one.

    cmas synth --config FILE --out GAINS [--solver clarabel|scs] [--maximize-rate]
    cmas synth --config FILE --sweep KEY=V1,V2,... --out DIR [--solver clarabel|scs]
    cmas synth --verify GAINS

``--verify`` also re-checks the run certificate beside the gain file (``<gains>.certificate.json``,
written by ``cmas certify``), when there is one: its hash, the gain file's hash, every invariance
cover and every run's reach; one that does not verify makes the answer 2.

``--maximize-rate`` (or ``maximize: decay_rate`` in the config) finds the largest certified decay
rate by bisection. ``--sweep`` writes a family of certified gain files, one per value of an
effort bound KEY (bounded: ``feedback_bounds.v_b``, ``feedback_bounds.omega_b``,
``feedback_bounds.scale``; repaired: ``effort.energy``), each of the largest certified decay rate,
into DIR as ``<config>-<key>-<value>.json``, with ``family.json`` (value, certified rate, file).

``main(argv)`` takes the arguments after ``synth``. Exit codes (:mod:`cmas_tools.usage`): 0 done
(certificate written / verified); 1 bad input (missing or malformed file, a bad field, a tampered
gain file); 2 no certificate (infeasible: nothing is written and a diagnosis is printed; or a gain
file that does not verify or carries no certificate).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from cmas_common.atomic import OutputError, check_writable_file, write_json_atomic
from cmas_common.resources import PACKAGE_URL, ResourceError, resolve_path
from cmas_leader import synthesis  # its solver names load CVXPY on first use: a refused input never does
from cmas_leader.gainfile import GainFileError, gainfile_data, load_gainfile, verify, write_gainfile
from cmas_leader.synthesis import SOLVERS, ConfigError, SynthesisConfig, load_config
from cmas_leader.validated.certificate import CertificateError, certificate_path, verify_certificate
from cmas_tools.usage import EXIT_NEGATIVE, EXIT_OK, ArgumentParser, UsageError, run_subcommand

EXIT_NO_CERTIFICATE = EXIT_NEGATIVE
GAIN_FILE_ROOM = 256 * 1024  # bytes free asked of --out's device before solving (gain files: 20-40 kB)


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="cmas synth",
        description="Synthesize or verify the leader's gain files.",
        epilog="exit codes: 0 done; 1 bad input (file, field, tampered gain file); "
        "2 no certificate (infeasible: nothing written, diagnosis printed; or a "
        "gain file that does not verify or carries no certificate)",
    )
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--config", metavar="FILE", help="synthesis config (YAML)")
    what.add_argument("--verify", metavar="GAINS", help="re-check a gain file with numpy")
    p.add_argument("--out", metavar="GAINS", help="gain file to write (with --config); a folder with --sweep")
    p.add_argument("--solver", choices=sorted(SOLVERS), help="override the config's solver")
    p.add_argument("--maximize-rate", action="store_true", help="find the largest certified decay rate (bisection)")
    p.add_argument(
        "--sweep",
        metavar="KEY=V1,V2,...",
        help="a family along an effort bound: one gain file per value, each of the largest certified rate",
    )
    return p


def parse_sweep(text: str) -> tuple[str, list[float]]:
    """``KEY=V1,V2,...`` as the key and its values (positive numbers, at least one)."""
    key, sep, rest = text.partition("=")
    if not sep or not key.strip() or not rest.strip():
        raise UsageError(f"--sweep: expected KEY=V1,V2,..., got {text!r}")
    values = []
    for item in rest.split(","):
        try:
            value = float(item)
        except ValueError:
            raise UsageError(f"--sweep: {item.strip()!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise UsageError(f"--sweep: values must be positive numbers, got {item.strip()!r}")
        values.append(value)
    if len(set(values)) != len(values):
        raise UsageError("--sweep: a value is given twice")
    return key.strip(), values


def _progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _synthesize(config: SynthesisConfig, config_path: str, out: str, solver: str | None) -> int:
    if solver is not None:
        config = replace(config, solver=solver)
    outcome = synthesis.synthesize(config, _progress)
    if not isinstance(outcome, synthesis.Certified):
        print(outcome.render())
        print(f"nothing written to {out}")
        return EXIT_NO_CERTIFICATE
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    data = gainfile_data(outcome, f"cmas synth --config {config_path} --solver {config.solver} ({stamp})")
    try:
        write_gainfile(out, data)
    except OSError as exc:  # e.g. the disk filled while solving: atomic, so nothing half-written stays
        raise UsageError(f"--out: cannot write {out}: {exc.strerror}; nothing was written") from None
    print(
        f"{out}: {config.formulation} gains for {config.space.n_vertices} vertices, "
        f"{outcome.solver.name} {outcome.solver.status} in {outcome.solver.solve_time:.2f} s "
        f"(total {outcome.solver.wall_time:.2f} s)"
    )
    print(outcome.verification.render())
    rate = synthesis.certified_rate_of(outcome)
    if rate is not None:
        print(f"certified decay rate: {rate:.5g} 1/s (dV/dt <= -2 alpha V)")
    return EXIT_OK


def _family(config: SynthesisConfig, config_path: str, out: str, sweep: tuple[str, list[float]]) -> int:
    key, values = sweep
    try:
        for value in values:
            synthesis.with_parameter(config, key, value)  # refuse a key or value before solving anything
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    folder = Path(out)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out: cannot make the folder {out}: {exc.strerror}") from None
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    family = synthesis.synthesize_family(config, key, values, _progress)
    members = []
    stem = Path(config_path).stem
    for value, outcome in family:
        entry: dict = {"value": value}
        if isinstance(outcome, synthesis.Certified):
            name = f"{stem}-{key.split('.')[-1]}-{value:g}.json"
            data = gainfile_data(
                outcome,
                f"cmas synth --config {config_path} --sweep {key}=... --solver {config.solver}: "
                f"member {key} = {value:g} ({stamp})",
            )
            try:
                write_gainfile(folder / name, data)
            except OSError as exc:
                raise UsageError(f"--out: cannot write {folder / name}: {exc.strerror}") from None
            entry.update(
                file=name,
                certified_decay_rate=synthesis.certified_rate_of(outcome),
                asked_decay_rate=float(outcome.config.parameters.decay_rate),
            )
        else:
            entry.update(file=None, certified_decay_rate=None, reason=outcome.reason)
        members.append(entry)
    write_json_atomic(
        folder / "family.json",
        {"config": config_path, "formulation": config.formulation, "key": key, "members": members},
    )
    print(f"{'value':>10}  {'certified decay rate (1/s)':>27}  file")
    for m in members:
        rate = m["certified_decay_rate"]
        print(f"{m['value']:>10g}  {'none' if rate is None else f'{rate:.5g}':>27}  {m['file'] or m.get('reason')}")
    print(f"family of {len(members)} in {folder} (family.json)")
    return EXIT_OK if all(m["file"] for m in members) else EXIT_NO_CERTIFICATE


def _verify(path: str) -> int:
    gf = load_gainfile(path)
    report = verify(gf)
    if not report.certified:
        print(f"{path}: NOT a certificate ({gf.formulation} gains, certified: false).")
    elif report.passed:
        print(f"{path}: {gf.formulation} certificate verified.")
    else:
        print(f"{path}: the stored certificate does NOT verify.")
    print(report.render())
    return EXIT_OK if report.passed and _verify_run_certificate(gf) else EXIT_NO_CERTIFICATE


def _verify_run_certificate(gf) -> bool:
    """The run certificate beside the gain file (``cmas certify``), if there is one, re-checked:
    True when there is none or it verifies. A file that cannot be read raises CertificateError."""
    path = certificate_path(gf.path)
    if not path.is_file():
        return True
    check = verify_certificate(path, gf)
    print(f"{path}: run certificate {'verified' if check.passed else 'does NOT verify'}.")
    print(check.render())
    return check.passed


def installed(path: str) -> str:
    """A file argument as given, or the installed file a ``package://<package>/<path>`` names."""
    return str(resolve_path(path)) if path.startswith(PACKAGE_URL) else path


def command(argv: list[str]) -> int:
    """``cmas synth`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""

    args = _parser().parse_args(argv)
    if args.config is not None and args.out is None:
        raise UsageError("--out GAINS is required with --config")
    if args.verify is not None and (
        args.out is not None or args.solver is not None or args.sweep is not None or args.maximize_rate
    ):
        raise UsageError("--verify takes no --out, --solver, --sweep or --maximize-rate")
    sweep = parse_sweep(args.sweep) if args.sweep is not None else None
    option = "--config" if args.config is not None else "--verify"
    try:
        path = installed(args.config if args.config is not None else args.verify)
    except ResourceError as exc:
        raise UsageError(f"{option}: {exc}") from None
    try:
        if args.config is not None:
            config = load_config(path)  # every field checked, and the output, before the solver starts
            if args.solver is not None:
                config = replace(config, solver=args.solver)
            if args.maximize_rate:
                if config.formulation not in ("repaired", "bounded"):
                    raise UsageError(f"--maximize-rate: the {config.formulation} formulation has no decay rate option")
                config = replace(config, maximize="decay_rate")
            if sweep is not None:
                return _family(config, path, args.out, sweep)
            check_writable_file(args.out, GAIN_FILE_ROOM)
            return _synthesize(config, path, args.out, None)
        return _verify(path)
    except OutputError as exc:
        raise UsageError(f"--out: {exc}") from None
    except (ConfigError, GainFileError, ResourceError, CertificateError) as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"{exc.filename or ''}: {exc.strerror}") from None


def main(argv: Sequence[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("synth", command, argv)


if __name__ == "__main__":
    sys.exit(main())
