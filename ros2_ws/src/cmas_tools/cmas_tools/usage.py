"""Exit codes, errors, signals and the ROS domain: the same for every cmas subcommand.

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
import contextlib
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from cmas_common.resources import ResourceError, resolve_path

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


class SignalInterrupt(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread: it unwinds as Ctrl-C does (every ``except
    KeyboardInterrupt`` and ``finally`` runs) and gives exit 128 + the signal's number."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def interrupt_exit_code(exc: KeyboardInterrupt) -> int:
    """130 for Ctrl-C, 128 + the signal's number for a :class:`SignalInterrupt`."""
    return 128 + exc.signum if isinstance(exc, SignalInterrupt) else EXIT_SIGINT


def interrupt_name(exc: KeyboardInterrupt) -> str:
    """The signal that raised ``exc``: ``SIGTERM``, ``SIGHUP`` or ``SIGINT``."""
    return signal.Signals(exc.signum).name if isinstance(exc, SignalInterrupt) else "SIGINT"


def interrupt_for(signum: int) -> KeyboardInterrupt:
    """The exception :func:`interrupts_raise` raises for ``signum``: ``KeyboardInterrupt`` for
    SIGINT, a :class:`SignalInterrupt` for any other."""
    return KeyboardInterrupt() if signum == signal.SIGINT else SignalInterrupt(signum)


class _Shield:
    """Whether the main thread is inside an rclpy call (``depth`` > 0, :data:`rclpy_shield`), and
    the signals noted there, to be raised when it leaves the outermost one.

    A Python signal handler runs in the main thread wherever it is, also inside Python code that
    rclpy's C++ calls: the constructor of a message it takes, a subscription's callback. An
    exception raised there is lost in the conversion (pybind11: ``RuntimeError: Unable to convert
    call argument '0' to Python object``), so inside the shield the handler of
    :func:`interrupts_raise` only notes the signal. Only the main thread counts: no handler runs
    in any other."""

    def __init__(self) -> None:
        self.depth = 0
        self.noted: list[int] = []

    def __enter__(self) -> None:
        if threading.get_ident() == threading.main_thread().ident:
            self.depth += 1

    def __exit__(self, *exc_info) -> None:
        if threading.get_ident() != threading.main_thread().ident:
            return
        self.depth -= 1
        if self.depth == 0 and self.noted:
            signum = self.noted[0]  # the first one, as if it had been raised when it came
            self.noted.clear()
            raise interrupt_for(signum)


#: ``with rclpy_shield:`` around a call into rclpy that may run Python code from C++ (spinning an
#: executor: taking messages, running callbacks): a signal that arrives inside is raised, as
#: :func:`interrupts_raise` raises it, when the outermost shield is left. Reentrant.
rclpy_shield = _Shield()


def _on_signal(signum, frame) -> None:
    """The handler of :func:`interrupts_raise`: inside :data:`rclpy_shield`, note the signal;
    elsewhere raise it (``KeyboardInterrupt`` or :class:`SignalInterrupt`)."""
    if rclpy_shield.depth > 0:
        rclpy_shield.noted.append(signum)
        return
    rclpy_shield.noted.clear()  # raised now: none is left to raise again at a shield's end
    raise interrupt_for(signum)


def spin_once(executor, timeout_sec: float) -> None:
    """``executor.spin_once(timeout_sec=...)`` inside :data:`rclpy_shield`: a signal during it is
    raised once it returns."""
    with rclpy_shield:
        executor.spin_once(timeout_sec=timeout_sec)


#: The longest :func:`spin_until_future_complete` spins before it looks at the signals noted (s).
SHIELD_STEP_S = 0.1


def spin_until_future_complete(executor, future, timeout_sec: float) -> None:
    """Spin ``executor`` until ``future`` is done or ``timeout_sec`` passed, as rclpy's method of
    that name does, in :func:`spin_once` steps of at most :data:`SHIELD_STEP_S`: a signal is
    raised between two steps, not at the end of the whole wait."""
    deadline = time.monotonic() + timeout_sec
    while not future.done():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return
        spin_once(executor, min(SHIELD_STEP_S, remaining))


@contextlib.contextmanager
def interrupts_raise() -> Iterator[None]:
    """While inside: SIGINT raises ``KeyboardInterrupt`` (even if the shell started the process with
    it ignored), SIGTERM and SIGHUP raise :class:`SignalInterrupt` (SIGHUP not if ignored, as under
    ``nohup``); inside :data:`rclpy_shield`, when the shield is left. The previous handlers come
    back on leaving. Outside the main thread: no change."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    wanted = [signal.SIGINT, signal.SIGTERM]
    if signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN:
        wanted.append(signal.SIGHUP)
    previous = {signum: signal.signal(signum, _on_signal) for signum in wanted}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


@contextlib.contextmanager
def signals_deferred(announce: str) -> Iterator[list[int]]:
    """While inside (a run stopping its nodes): SIGINT, SIGTERM and SIGHUP do not interrupt; each
    is noted (in the list yielded) and answered on stderr with ``announce``, so a second Ctrl-C
    cannot cut the stop short and leave nodes running or a bag unfinished. This holds inside
    :data:`rclpy_shield` too: a shield left within raises nothing."""
    arrived: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield arrived
        return

    def note(signum, frame):
        arrived.append(signum)
        print(f"\n{announce} ({signal.Signals(signum).name} noted)", file=sys.stderr, flush=True)

    previous = {signum: signal.signal(signum, note) for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        yield arrived
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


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


#: How messages of the library layers name a keyword argument, and the option a command line takes.
_OPTION_TERMS = {
    "pass allow_uncertified": "pass --allow-uncertified",
    "open it with allow_truncated=True": "pass --allow-truncated",
}


def in_option_terms(message: str) -> str:
    """``message`` with the keyword arguments it names as the command line's options."""
    for keyword, option in _OPTION_TERMS.items():
        message = message.replace(keyword, option)
    return message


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
