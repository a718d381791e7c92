"""Signals in a cmas subcommand: SIGINT, SIGTERM and SIGHUP unwind as Ctrl-C does, also while rclpy
runs Python code from C++ (:data:`rclpy_shield`), and a run's stop is not cut short
(:func:`signals_deferred`)."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Iterator


class SignalInterrupt(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread: it unwinds as Ctrl-C does (every ``except
    KeyboardInterrupt`` and ``finally`` runs) and gives exit 128 + the signal's number."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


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
