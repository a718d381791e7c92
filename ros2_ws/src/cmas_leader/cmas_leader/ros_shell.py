"""What every cmas node shares: QoS, message conversions, publication counts, a clean main.

The nodes of all three packages (leader, followers, simulator, recorder) use this module, so
QoS choices, the heading convention and the shutdown sequence are written down once.
"""

from __future__ import annotations

import faulthandler
import math
import os
import signal
import sys
import threading
import time
from typing import Callable, Iterable

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Subscriptions to the data topics of a run (odom, cmd_vel, state, tracking_error, /clock):
#: reliable, volatile, keep-last 10. Reliable because a follower's consensus input and the
#: recorded bag must not lose messages silently; a lost odometry or command is then a detected
#: fault (stale data), not noise. Keep-last 10 holds a few control periods of backlog without
#: unbounded memory. Volatile: an agent never receives old commands or states on joining late.
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Publishers of those topics: reliable, transient-local, keep-last 1000. A reliable writer only
#: resends what is still in its history: 1000 samples (20 s at 50 Hz) let a reader that falls
#: behind, such as the recorder of a run at full speed, catch up without losing a message, where
#: 10 would be overwritten. Discovery matches each writer to each reader on its own schedule, so a
#: recorder that the graph already shows may still be matching a writer when the clock starts; a
#: transient-local writer hands such a late reader its history (the bag stays complete), while
#: volatile readers, the agents and the simulator, still get nothing old (nobody drives on stale
#: commands).
PUBLISHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


#: How long, in all, a stopping node waits for its readers (the recorder) to acknowledge what it
#: sent: unacknowledged samples die with the process. A reader that died without saying goodbye
#: holds the wait until its deadline, so it is bounded (cmas run's stop grace allows for it).
ACK_WAIT_S = 5.0

#: How long a node's teardown (executor shutdown, node destruction) may take once its data is
#: flushed; it normally takes well under a second. Past it the process ends itself by SIGALRM.
TEARDOWN_S = 5.0

#: The exit status a parent sees from a node whose teardown outlasted TEARDOWN_S: killed by
#: SIGALRM, after its data was flushed, so the run's data is complete (see run_node).
TEARDOWN_TIMED_OUT = -signal.SIGALRM


def wait_for_acknowledgements(publishers, budget: float = ACK_WAIT_S) -> bool:
    """Seal ``publishers`` (CountingPublishers: they send nothing more), then wait until every
    reader acknowledged what they sent, at most ``budget`` seconds in all; return whether they
    all did. A node calls it when it finishes, before writing its counts."""
    from rclpy.duration import Duration

    for p in publishers:
        p.sealed = True
    deadline = time.monotonic() + budget
    acked = True
    for p in publishers:
        remaining = max(0.0, deadline - time.monotonic())
        acked = p.publisher.wait_for_all_acked(timeout=Duration(seconds=remaining)) and acked
    return acked


def yaw_from_quaternion(q) -> float:
    """Heading (rad, in (-pi, pi]) of a planar orientation quaternion (x, y, z, w fields)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def set_quaternion_from_yaw(q, yaw: float) -> None:
    """Write the planar rotation by ``yaw`` into a geometry_msgs Quaternion."""
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


class HeadingUnwrapper:
    """Turns a sequence of wrapped headings into a continuous one (the consensus needs laps)."""

    def __init__(self, initial: float | None = None):
        self.value = initial

    def __call__(self, wrapped: float) -> float:
        if self.value is None:
            self.value = wrapped
        else:
            self.value += math.remainder(wrapped - self.value, 2.0 * math.pi)
        return self.value


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces Time as float seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def time_msg(t: float):
    """Float seconds as a builtin_interfaces Time (rounded to the nanosecond)."""
    from builtin_interfaces.msg import Time

    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class CountingPublisher:
    """A publisher that counts what it sent (the run checks the bag holds every message). Once
    ``sealed`` (its node finishing) it sends nothing more, so the count stays the truth."""

    def __init__(self, node, msg_type, topic: str, qos=PUBLISHED_QOS):
        self.publisher = node.create_publisher(msg_type, topic, qos)
        self.count = 0
        self.sealed = False

    @property
    def topic(self) -> str:
        return self.publisher.topic_name

    def publish(self, msg) -> None:
        if self.sealed:
            return
        self.publisher.publish(msg)
        self.count += 1


def publication_counts(publishers) -> dict[str, int]:
    return {p.topic: p.count for p in publishers}


def drain(node, executor, context, limit: float = 30.0) -> None:
    """After the stop signal, keep spinning while ``node.activity()`` (a count of work done, e.g.
    messages recorded) still moves, until it has been still for ``node.drain_seconds`` or
    ``limit`` seconds passed: a recorder behind its publishers must not drop what DDS delivered."""
    activity = getattr(node, "activity", None)
    quiet = float(getattr(node, "drain_seconds", 0.0))
    if activity is None or quiet <= 0:
        return
    deadline = time.monotonic() + limit
    last, still_since = activity(), time.monotonic()
    while context.ok() and time.monotonic() < deadline and time.monotonic() - still_since < quiet:
        executor.spin_once(timeout_sec=0.02)
        now = activity()
        if now != last:
            last, still_since = now, time.monotonic()


def run_node(make_node: Callable[..., object], argv: list[str] | None = None) -> int:
    """The ``main`` of every cmas node process: :func:`run_nodes` with one node.

    ``make_node(context=...)`` builds the node. A node may set ``node.done = True`` to stop the
    process (the simulator does at the end of the mission) and ``node.exit_code``; it may define
    ``activity()`` and ``drain_seconds`` (see :func:`drain`) and ``finish()`` (flush, write
    statistics), which no second signal can cut short; the teardown after it is bounded by
    ``TEARDOWN_S``.
    """
    return run_nodes(lambda context: [make_node(context=context)], argv, getattr(make_node, "__name__", "cmas node"))


def run_nodes(make_nodes: Callable[..., Iterable], argv: list[str] | None = None, name: str = "cmas nodes") -> int:
    """Init, spin the nodes ``make_nodes(context)`` yields on one executor until SIGINT/SIGTERM or
    until one of them is done, then drain and finish them, and shut down cleanly (see
    :func:`run_node`). ``name`` names the process in a configuration error.

    When a node is done, every node keeps spinning until the recorders (nodes that define
    ``activity()``) are quiet, so the others answer what it sent last. Then the other nodes stop
    acting and finish, and the recorders drain what DDS delivered and finish last, so a recorder
    in the same process keeps everything the others sent. The executor is
    rclpy's EventsExecutor (about 0.6x the CPU, see docs/benchmarks.md) or, with
    ``CMAS_EXECUTOR=single``, the SingleThreadedExecutor. Both are spun with ``spin_once``:
    rclpy 7.1.6's ``EventsExecutor.spin()`` fires no timers, sees no signals and keeps a core busy.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    use_events_executor = os.environ.get("CMAS_EXECUTOR", "events") != "single"
    args = sys.argv if argv is None else argv
    context = rclpy.context.Context()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    nodes: list = []
    executor = None
    status = 0
    built = False
    try:
        for node in make_nodes(context):  # one by one: if a later one fails, those built still finish
            nodes.append(node)
        built = True
        if use_events_executor:
            from rclpy.experimental import EventsExecutor

            executor = EventsExecutor(context=context)
        else:
            executor = SingleThreadedExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        while not stop.is_set() and not any(getattr(n, "done", False) for n in nodes) and context.ok():
            executor.spin_once(timeout_sec=0.05)
        if not stop.is_set():  # a node is done (the simulator): the others still answer what it sent last
            for node in nodes:
                drain(node, executor, context)
        status = next((int(n.exit_code) for n in nodes if getattr(n, "exit_code", 0)), 0)
    except (ValueError, OSError) as exc:  # configuration errors: one clear line
        print(f"{nodes[0].get_fully_qualified_name() if built and len(nodes) == 1 else name}: error: {exc}", file=sys.stderr)
        status = 1
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        senders = [n for n in nodes if not hasattr(n, "activity")]
        recorders = [n for n in nodes if hasattr(n, "activity")]
        if executor is not None:  # they stop acting first: no message after their counts, none during the drain
            for node in senders:
                executor.remove_node(node)
        for node in senders:
            failed = finish(node)
            status = status or failed
        if executor is not None:
            for node in recorders:
                try:
                    drain(node, executor, context)
                except Exception as exc:  # a failing drain must not skip the bag's close nor the teardown
                    print(f"{node.get_fully_qualified_name()}: error while draining: {exc}", file=sys.stderr)
                    status = status or 1
        for node in recorders:
            failed = finish(node)
            status = status or failed
        # Everything worth keeping is flushed by now. rclpy 7.1.6 was seen, rarely, to spin forever in
        # destroy_node() after an EventsExecutor shutdown, holding the GIL, so no Python watchdog
        # can run. Remove the nodes from the executor first; if the teardown still outlasts
        # TEARDOWN_S, faulthandler's C thread prints where it hangs and the kernel's SIGALRM ends
        # the process (TEARDOWN_TIMED_OUT), which cmas run tells apart from a failure.
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        faulthandler.dump_traceback_later(TEARDOWN_S, exit=False)
        signal.setitimer(signal.ITIMER_REAL, TEARDOWN_S + 0.5)
        try:
            if executor is not None:
                for node in recorders:  # the others left it before finishing
                    executor.remove_node(node)
                executor.shutdown()
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            faulthandler.cancel_dump_traceback_later()
    return status


def finish(node) -> int:
    """Call ``node.finish()`` if it has one; 1 if it failed (reported), else 0. A failing flush
    must not hide the run's own outcome, nor stop the other nodes' flushes."""
    if not hasattr(node, "finish"):
        return 0
    try:
        node.finish()
    except Exception as exc:
        print(f"{node.get_fully_qualified_name()}: error while finishing: {exc}", file=sys.stderr)
        return 1
    return 0
