"""Exit codes, errors and the ROS domain: the same for every cmas subcommand (signals: :mod:`cmas_tools.signals`).

exit codes:
  0    success (--help included)
  1    bad input: a bad argument, or a file or field it names that is missing, unreadable or
       invalid; one line on stderr, "cmas <subcommand>: error: <what>", naming the argument,
       file or field
  2    the job ran and its answer is negative: synth, no certificate (or a gain file that does
       not verify); replay --check-controller, commands differ; run, the run failed (a node
       died, discovery incomplete, no metrics from the bag); compare, a run failed
  129  stopped by SIGHUP, 130 by SIGINT (Ctrl-C), 143 by SIGTERM; a run still stops its nodes
       and finalizes its bag
ROS domain: --domain-id N, 0..101 (the ROS 2 range on Linux); default $ROS_DOMAIN_ID if set, else 64.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from cmas_common.resources import ResourceError, resolve_path
from cmas_tools.signals import SignalInterrupt, interrupt_name, interrupts_raise

EXIT_OK, EXIT_BAD_INPUT, EXIT_NEGATIVE = 0, 1, 2
EXIT_SIGHUP, EXIT_SIGINT, EXIT_SIGTERM = 128 + signal.SIGHUP, 128 + signal.SIGINT, 128 + signal.SIGTERM

DEFAULT_DOMAIN_ID = 64
DOMAIN_ID_MIN, DOMAIN_ID_MAX = 0, 101
_FROM_ENVIRONMENT = object()  # the --domain-id default, resolved after parsing (see ArgumentParser)
#: Where a parsed ``args.domain_id`` came from (``args.domain_id_source``): the option itself, the
#: exported ``$ROS_DOMAIN_ID`` (the user's default), or neither (cmas's own default).
DOMAIN_FROM_OPTION, DOMAIN_FROM_ENVIRONMENT, DOMAIN_FROM_DEFAULT = "--domain-id", "ROS_DOMAIN_ID", "default"


class UsageError(Exception):
    """Bad input (an argument, or a file or field it names): :func:`run_subcommand` prints it as
    one line ``cmas <subcommand>: error: <message>`` and returns 1."""


def interrupt_exit_code(exc: KeyboardInterrupt) -> int:
    """130 for Ctrl-C, 128 + the signal's number for a :class:`SignalInterrupt`."""
    return 128 + exc.signum if isinstance(exc, SignalInterrupt) else EXIT_SIGINT


def _one_line(message: str) -> str:
    return " ".join(line.strip() for line in message.splitlines() if line.strip())


def print_error(name: str, message: str) -> None:
    """The one line of a bad input: ``cmas <name>: error: <message>`` on stderr."""
    print(f"cmas {name}: error: {_one_line(message)}", file=sys.stderr)


def run_subcommand(name: str, body: Callable[[list[str]], int | None], argv: Sequence[str] | None) -> int:
    """``body(argv)`` (``sys.argv[1:]`` if ``argv`` is None) as ``cmas <name>``, with the exit codes
    of this module: :class:`UsageError` -> its line and 1; ``--help`` -> 0; SIGINT, SIGTERM, SIGHUP ->
    unwind, one line, 130, 143, 129. Otherwise ``body``'s own code (None: 0)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        with interrupts_raise():
            return int(body(argv) or EXIT_OK)
    except UsageError as exc:
        print_error(name, str(exc))
        return EXIT_BAD_INPUT
    except SystemExit as exc:  # ArgumentParser.exit: --help (its text is printed)
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    except KeyboardInterrupt as exc:
        print(f"cmas {name}: interrupted by {interrupt_name(exc)}", file=sys.stderr)
        return interrupt_exit_code(exc)


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a bad argument raises :class:`UsageError` (``--rate: invalid float value: 'x'``)
    instead of exiting 2, which means "a negative answer" here; and ``--domain-id`` as
    :meth:`add_domain_id_argument` defines it."""

    def error(self, message: str):
        raise UsageError(message.removeprefix("argument "))

    def add_domain_id_argument(self, what: str) -> None:
        """``--domain-id N``: 0..101, default ``$ROS_DOMAIN_ID`` if set, else 64; ``what`` completes
        "ROS_DOMAIN_ID ..." in the help."""
        self.add_argument(
            "--domain-id",
            type=domain_id,
            default=_FROM_ENVIRONMENT,
            metavar="N",
            help=f"ROS_DOMAIN_ID {what}, {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX} "
            f"(default: $ROS_DOMAIN_ID if set, else {DEFAULT_DOMAIN_ID})",
        )

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if getattr(namespace, "domain_id", None) is _FROM_ENVIRONMENT:
            namespace.domain_id = default_domain_id()
            exported = bool(os.environ.get("ROS_DOMAIN_ID", "").strip())
            # exported: the user's default, which a run keeps unless a file of its own says otherwise;
            # neither: any free domain will do
            namespace.domain_id_source = DOMAIN_FROM_ENVIRONMENT if exported else DOMAIN_FROM_DEFAULT
            namespace.domain_id_given = exported
        elif hasattr(namespace, "domain_id"):
            namespace.domain_id_source = DOMAIN_FROM_OPTION
            namespace.domain_id_given = True
        return namespace, extras


def _domain_id_or_none(text: str) -> int | None:
    try:
        value = int(text)
    except ValueError:
        return None
    return value if DOMAIN_ID_MIN <= value <= DOMAIN_ID_MAX else None


def domain_id(text: str) -> int:
    """The argparse type of ``--domain-id``: an integer in 0..101."""
    value = _domain_id_or_none(text)
    if value is None:
        raise argparse.ArgumentTypeError(f"expected {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX}, got {text}")
    return value


def default_domain_id() -> int:
    """``$ROS_DOMAIN_ID`` if set (and not empty), else 64; a value outside 0..101 is a UsageError."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return DEFAULT_DOMAIN_ID
    value = _domain_id_or_none(text)
    if value is None:
        raise UsageError(
            f"ROS_DOMAIN_ID (the --domain-id default): expected {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX}, got {text}"
        )
    return value


def positive_seconds(text: str) -> float:
    """The argparse type of a duration or timeout: a finite number of seconds above 0."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text}")
    return value


def gain_file(text: str) -> Path:
    """A ``--gains`` argument: a gain file's path or ``package://<package>/<path>``, which must
    exist (argparse ``type=``; the parser turns the error into a usage error naming --gains)."""
    try:
        path = resolve_path(text)
    except ResourceError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no such gain file: {text}")
    return path
