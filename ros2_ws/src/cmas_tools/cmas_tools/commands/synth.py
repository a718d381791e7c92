"""``cmas synth``: synthesize certified gain files, or verify one.

    cmas synth --config FILE --out GAINS [--solver clarabel|scs]
    cmas synth --verify GAINS

``main(argv)`` takes the arguments after ``synth``. Exit codes (:mod:`cmas_tools.usage`): 0 done
(certificate written / verified); 1 bad input (missing or malformed file, a bad field, a tampered
gain file); 2 no certificate (infeasible: nothing is written and a diagnosis is printed; or a gain
file that does not verify or carries no certificate).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import sys
from collections.abc import Sequence
from dataclasses import replace

from cmas_common.atomic import OutputError, check_writable_file
from cmas_common.resources import PACKAGE_URL, ResourceError, resolve_path
from cmas_leader.gainfile import GainFileError, gainfile_data, load_gainfile, verify, write_gainfile
from cmas_leader.synthesis import SOLVERS, Certified, ConfigError, SynthesisConfig, load_config, synthesize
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
    p.add_argument("--out", metavar="GAINS", help="gain file to write (with --config)")
    p.add_argument("--solver", choices=sorted(SOLVERS), help="override the config's solver")
    return p


def _progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _synthesize(config: SynthesisConfig, config_path: str, out: str, solver: str | None) -> int:
    if solver is not None:
        config = replace(config, solver=solver)
    outcome = synthesize(config, _progress)
    if not isinstance(outcome, Certified):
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
    return EXIT_OK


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
    return EXIT_OK if report.passed else EXIT_NO_CERTIFICATE


def installed(path: str) -> str:
    """A file argument as given, or the installed file a ``package://<package>/<path>`` names."""
    return str(resolve_path(path)) if path.startswith(PACKAGE_URL) else path


def command(argv: list[str]) -> int:
    """``cmas synth`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""

    args = _parser().parse_args(argv)
    if args.config is not None and args.out is None:
        raise UsageError("--out GAINS is required with --config")
    if args.verify is not None and (args.out is not None or args.solver is not None):
        raise UsageError("--verify takes no --out or --solver")
    option = "--config" if args.config is not None else "--verify"
    try:
        path = installed(args.config if args.config is not None else args.verify)
    except ResourceError as exc:
        raise UsageError(f"{option}: {exc}") from None
    try:
        if args.config is not None:
            config = load_config(path)  # every field checked, and the output, before the solver starts
            check_writable_file(args.out, GAIN_FILE_ROOM)
            return _synthesize(config, path, args.out, args.solver)
        return _verify(path)
    except OutputError as exc:
        raise UsageError(f"--out: {exc}") from None
    except (ConfigError, GainFileError, ResourceError) as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"{exc.filename or ''}: {exc.strerror}") from None


def main(argv: Sequence[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("synth", command, argv)


if __name__ == "__main__":
    sys.exit(main())
