"""The ``main`` of every cmas node process, and the contract between it and its nodes.

A node that :func:`run_nodes` manages offers :class:`ManagedNode`; :class:`Managed` gives every
member a default, so a node subclasses ``Managed`` (before ``rclpy.node.Node``) and overrides only
what it needs:

- ``done`` (set True to end the process: the simulator does at the end of the mission) and
  ``exit_code`` (the process's status when it is done);
- ``drain_seconds`` > 0 makes it a *recorder*: after the stop it keeps spinning while
  ``activity()`` (a count of work done, e.g. messages recorded) still moves, until it has been
  still that long, and it finishes after every other node, so it keeps what they sent last;
- ``finish()``: flush, write statistics; called once at the stop, never cut short by a second
  signal, and bounded afterwards by ``TEARDOWN_S``.
"""

from __future__ import annotations

import cProfile
import faulthandler
import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, Protocol, cast, runtime_checkable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from cmas_common.publishers import shared_deadline
from cmas_common.slow_paths import slow_path

#: How long a node's teardown (executor shutdown, node destruction) may take once its data is
#: flushed; it normally takes well under a second. Past it the process ends itself by SIGALRM.
TEARDOWN_S = 5.0

#: The exit status a parent sees from a node whose teardown outlasted TEARDOWN_S: killed by
#: SIGALRM, after its data was flushed, so the run's data is complete (see run_nodes).
TEARDOWN_TIMED_OUT = -signal.SIGALRM


#: How often (wall s) the spin loop looks whether a node is done, the context shut down or a
#: signal asked to stop. Between two looks the executor handles every event and timer itself
#: (``spin_until_future_complete`` on a future nothing completes): ``spin_once`` handles one
#: event per Python call, and that call, with the ``Context.ok`` the events executor makes in
#: Python for each, cost about 3 us an event (docs/benchmarks.md, "Real-time limit").
DONE_CHECK_S = 0.05
#: The old loop (``CMAS_SLOW_PATHS=spin``): ``spin_once``, looking every 2 ms.
SPIN_ONCE_CHECK_S = 0.002


@runtime_checkable
class ManagedNode(Protocol):
    """What :func:`run_nodes` needs of a node (an rclpy ``Node`` that also offers these)."""

    done: bool
    exit_code: int
    drain_seconds: float

    def activity(self) -> int:
        """A count of work done (a recorder's messages written); see :func:`drain`."""
        ...

    def finish(self) -> None:
        """Flush and write statistics, once, when the process stops."""
        ...

    def get_fully_qualified_name(self) -> str: ...

    def destroy_node(self) -> None: ...


class Managed:
    """The defaults of :class:`ManagedNode`: never done, status 0, not a recorder, nothing to
    flush. Put it before ``rclpy.node.Node`` among a node's bases."""

    done: bool = False
    exit_code: int = 0
    drain_seconds: float = 0.0

    def activity(self) -> int:
        return 0

    def finish(self) -> None:
        return None


def is_recorder(node: ManagedNode) -> bool:
    """A node that drains what DDS delivered before it finishes (``drain_seconds`` > 0)."""
    return node.drain_seconds > 0


def drain(node: ManagedNode, executor, context: Context, limit: float = 30.0) -> None:
    """Keep spinning while ``node.activity()`` still moves, until it has been still for
    ``node.drain_seconds`` or ``limit`` seconds passed: a recorder behind its publishers must not
    drop what DDS delivered. Nothing to do for a node that is not a recorder."""
    if not is_recorder(node):
        return
    deadline = time.monotonic() + limit
    last, still_since = node.activity(), time.monotonic()
    while context.ok() and time.monotonic() < deadline and time.monotonic() - still_since < node.drain_seconds:
        executor.spin_once(timeout_sec=0.02)
        now = node.activity()
        if now != last:
            last, still_since = now, time.monotonic()


def run_node(make_node: Callable[..., ManagedNode], argv: list[str] | None = None) -> int:
    """The ``main`` of a one-node process: :func:`run_nodes` with ``make_node(context=...)``."""
    return run_nodes(lambda context: [make_node(context=context)], argv, getattr(make_node, "__name__", "cmas node"))


def freeze_what_was_built() -> None:
    """Move every object alive now (the nodes, their tables, the modules) out of the garbage
    collector's full collections (``gc.freeze``), so a collection mid-run walks only what the run
    built since. At 100 robots in one process (20 s lockstep, docs/benchmarks.md) a full collection
    mid-run took 66-70 ms; with the freeze 18-26 ms, and with the recorder's memory out of the
    collector's walk too, none came. ``CMAS_SLOW_PATHS=gc`` leaves them in."""
    if not slow_path("gc"):
        gc.collect()
        gc.freeze()


def run_nodes(
    make_nodes: Callable[[Context], Iterable[ManagedNode]], argv: list[str] | None = None, name: str = "cmas nodes"
) -> int:
    """Init, spin the nodes ``make_nodes(context)`` yields on one executor until SIGINT/SIGTERM or
    until one of them is done, then drain and finish them, and shut down cleanly; return the
    process's exit status. ``name`` names the process in a configuration error.

    When a node is done, every node keeps spinning until the recorders are quiet, so the others
    answer what it sent last. Then the other nodes stop acting and finish, and the recorders drain
    what DDS delivered and finish last, so a recorder in the same process keeps everything the
    others sent. The executor is rclpy's EventsExecutor (about 0.6x the CPU, see
    docs/benchmarks.md) or, with ``CMAS_EXECUTOR=single``, the SingleThreadedExecutor. Both are
    spun with ``spin_once``: rclpy 7.1.6's ``EventsExecutor.spin()`` fires no timers, sees no
    signals and keeps a core busy.
    """
    use_events_executor = os.environ.get("CMAS_EXECUTOR", "events") != "single"
    args = sys.argv if argv is None else argv
    profile_dir = os.environ.get("CMAS_PROFILE", "")  # benchmarks: cProfile of the spin, one file per process
    profiler = cProfile.Profile() if profile_dir else None
    # SIGINT and SIGTERM only set ``stop``, from before rclpy starts: a handler that raised would
    # do so wherever the main thread is, also inside rclpy's C++ building a message it takes (the
    # exception lost there as pybind11's "Unable to convert call argument"), or during rcl_init.
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    context = Context()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    nodes: list[ManagedNode] = []
    executor: Any = None  # EventsExecutor or SingleThreadedExecutor (EventsExecutor is no rclpy Executor subclass)
    status = 0
    built = False
    try:
        for node in make_nodes(context):  # one by one: if a later one fails, those built still finish
            if not isinstance(node, Node) or not isinstance(node, ManagedNode):
                raise TypeError(
                    f"{type(node).__name__} is not an rclpy Node offering ManagedNode (subclass Managed, Node)"
                )
            nodes.append(node)
        built = True
        executor = EventsExecutor(context=context) if use_events_executor else SingleThreadedExecutor(context=context)
        for node in nodes:
            executor.add_node(cast(Node, node))
        freeze_what_was_built()
        status = spin_nodes(executor, nodes, context, stop, profiler, profile_dir, name)
    except (ValueError, OSError) as exc:  # configuration errors: one clear line
        print(
            f"{nodes[0].get_fully_qualified_name() if built and len(nodes) == 1 else name}: error: {exc}",
            file=sys.stderr,
        )
        status = 1
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        status = finish_nodes(nodes, executor, context, status)
        tear_down(nodes, executor, context)
    return status


def spin_nodes(
    executor,
    nodes: list[ManagedNode],
    context: Context,
    stop: threading.Event,
    profiler: cProfile.Profile | None,
    profile_dir: str,
    name: str,
) -> int:
    """Spin ``nodes`` (under ``profiler``, if any, its statistics then in ``profile_dir``) until
    ``stop`` is set, a node is done or the context shut down; after a node is done, drain each
    while the others still answer. Return the first nonzero ``exit_code`` of the nodes, else 0."""
    if profiler is not None:
        profiler.enable()
    if slow_path("runner"):
        while not stop.is_set() and not any(n.done for n in nodes) and context.ok():
            executor.spin_once(timeout_sec=0.05)
    else:
        spin_until_done(executor, nodes, context, stop)
    if not stop.is_set():  # a node is done (the simulator): the others still answer what it sent last
        for node in nodes:
            drain(node, executor, context)
    status = next((int(n.exit_code) for n in nodes if n.exit_code), 0)
    if profiler is not None:
        profiler.disable()
        profiler.dump_stats(os.path.join(profile_dir, f"{name.rsplit('.', 1)[-1]}-{os.getpid()}.prof"))
    return status


def finish_nodes(nodes: list[ManagedNode], executor, context: Context, status: int) -> int:
    """At the stop: the nodes that are not recorders leave the executor and finish, then the
    recorders drain and finish last. Return ``status``, or, if it was 0, 1 for a failed drain or
    finish."""
    senders = [n for n in nodes if not is_recorder(n)]
    recorders = [n for n in nodes if is_recorder(n)]
    if executor is not None:  # they stop acting first: no message after their counts, none during the drain
        for node in senders:
            executor.remove_node(cast(Node, node))
    with shared_deadline():  # a dead reader is waited out once for the process, not once a node
        for node in senders:
            failed = finish(node)  # always called, whatever the status so far
            status = status or failed
    if executor is not None:
        for node in recorders:
            try:
                drain(node, executor, context)
            except Exception as exc:  # a failing drain must not skip the bag's close nor the teardown
                print(f"{node.get_fully_qualified_name()}: error while draining: {exc}", file=sys.stderr)
                status = status or 1
    for node in recorders:
        failed = finish(node)  # always called, whatever the status so far
        status = status or failed
    return status


def tear_down(nodes: list[ManagedNode], executor, context: Context) -> None:
    """Shut the executor down, destroy the nodes and the context, bounded by :data:`TEARDOWN_S`.

    Everything worth keeping is flushed by now. rclpy 7.1.6 was seen, rarely, to spin forever in
    destroy_node() after an EventsExecutor shutdown, holding the GIL, so no Python watchdog can
    run. Remove the nodes from the executor first; if the teardown still outlasts TEARDOWN_S,
    faulthandler's C thread prints where it hangs and the kernel's SIGALRM ends the process
    (TEARDOWN_TIMED_OUT), which cmas run tells apart from a failure."""
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    faulthandler.dump_traceback_later(TEARDOWN_S, exit=False)
    signal.setitimer(signal.ITIMER_REAL, TEARDOWN_S + 0.5)
    try:
        if executor is not None:
            for node in nodes:
                if is_recorder(node):  # the others left it before finishing
                    executor.remove_node(cast(Node, node))
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        faulthandler.cancel_dump_traceback_later()


def spin_until_done(executor, nodes: list[ManagedNode], context: Context, stop: threading.Event) -> None:
    """Spin until ``stop`` is set, a node is done or the context shut down, looked at every
    :data:`DONE_CHECK_S` of wall time; the executor handles the events in between."""
    if slow_path("spin"):
        next_check = 0.0
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_check:
                if any(n.done for n in nodes) or not context.ok():
                    return
                next_check = now + SPIN_ONCE_CHECK_S
            executor.spin_once(timeout_sec=0.05)
        return
    while not stop.is_set() and context.ok() and not any(n.done for n in nodes):
        # a new future each time: the executor adds a done-callback to the one it is given
        executor.spin_until_future_complete(Future(), timeout_sec=DONE_CHECK_S)


def finish(node: ManagedNode) -> int:
    """``node.finish()``; 1 if it failed (reported), else 0. A failing flush must not hide the
    run's own outcome, nor stop the other nodes' flushes."""
    try:
        node.finish()
    except Exception as exc:
        print(f"{node.get_fully_qualified_name()}: error while finishing: {exc}", file=sys.stderr)
        return 1
    return 0
