"""A run's start and its watch, through the runner's own ROS node: waiting for discovery, the start
gate, foreign publishers, supervision to the mission's end.

``cmas run`` waits until the ROS graph has every publisher and subscriber the scenario needs
(:func:`wait_for_graph`), starts the simulated clock once every node says its writers and readers
are matched (:func:`start_simulation`), then watches the processes until the simulator is done
(:func:`supervise`); a node that dies ends the run, named, with the end of its log, and the
team-wide stop (:class:`TeamStopWatch`) ends it ``stopped``.
"""

from __future__ import annotations

import time

from std_msgs.msg import Empty
from std_srvs.srv import Trigger
from tqdm import tqdm

from cmas_common.team_stop import TEAM_STOP_QOS, TEAM_STOP_TOPIC
from cmas_tools.launch.processes import (
    COMPLETE,
    Child,
    CpuMeter,
    Ending,
    Faults,
    Outcome,
    RunError,
    check_alive,
    death_notice,
    teardown_timed_out,
)
from cmas_tools.signals import spin_once, spin_until_future_complete


def unmatched(node, graph: dict[str, tuple[int, int]]) -> list[str]:
    """Each topic of ``graph`` (topic -> (publishers, subscribers) expected at least) that
    ``node`` does not see with as many yet, with the counts it sees."""
    return [
        f"{topic} (publishers {node.count_publishers(topic)}/{pubs}, subscribers {node.count_subscribers(topic)}/{subs})"
        for topic, (pubs, subs) in graph.items()
        if node.count_publishers(topic) < pubs or node.count_subscribers(topic) < subs
    ]


def wait_for_graph(node, executor, graph: dict[str, tuple[int, int]], children, timeout: float, start_client) -> None:
    """Spin until every topic has its publishers and subscribers and the start service is up."""
    deadline = time.monotonic() + timeout
    while True:
        check_alive(children)
        missing = unmatched(node, graph)
        if not missing and start_client.service_is_ready():
            return
        if time.monotonic() > deadline:
            raise RunError(
                f"discovery incomplete after {timeout:g} s: " + "; ".join(missing or ["/simulator/start service"])
            )
        spin_once(executor, 0.1)


class PublisherWatch:
    """The run's own publishers of each topic of its graph, as discovery found them before the
    start; a publisher that appears on one of those topics later is not the run's own (another
    ROS 2 system on the domain) and contaminates the run."""

    #: How often :meth:`foreign` looks at the graph (wall seconds).
    PERIOD_S = 1.0
    #: How long a foreign publisher whose node discovery has not named yet waits to be named (s).
    NAME_WAIT_S = 3.0

    def __init__(self, node, graph: dict[str, tuple[int, int]]):
        self.node = node
        self.own: dict[str, set[bytes]] = {}
        extra = []
        for topic, (publishers, _) in graph.items():
            infos = node.get_publishers_info_by_topic(topic)
            self.own[topic] = {bytes(info.endpoint_gid) for info in infos}
            if len(infos) > publishers:
                names = ", ".join(sorted({self._name(info) for info in infos}))
                extra.append(f"{topic} has {len(infos)} publishers, this run has {publishers} ({names})")
        if extra:
            raise RunError("another ROS 2 system publishes on this run's topics, on its domain: " + "; ".join(extra))
        self.next_check = time.monotonic() + self.PERIOD_S
        self.unnamed: dict[bytes, float] = {}  # foreign publishers seen, by GID: when first seen
        self.adopted: set[str] = set()  # nodes restarted by the run (--respawn): their new publishers are its own

    def adopt(self, nodes) -> None:
        """The run restarted ``nodes`` (fully qualified names): their new publishers are its own."""
        self.adopted.update(nodes)

    @staticmethod
    def _name(info) -> str:
        return f"{info.node_namespace.rstrip('/')}/{info.node_name}"

    def foreign(self, force: bool = False) -> str | None:
        """The first publisher that is not the run's own, as "topic (node ...)", or None; looks
        at most once per :data:`PERIOD_S` unless ``force``. Discovery can show an endpoint before
        its node's name: such a publisher is named at the next look, or unnamed after
        :data:`NAME_WAIT_S`."""
        if not force and time.monotonic() < self.next_check:
            return None
        self.next_check = time.monotonic() + self.PERIOD_S
        for topic, own in self.own.items():
            for info in self.node.get_publishers_info_by_topic(topic):
                gid = bytes(info.endpoint_gid)
                if gid in own:
                    continue
                name = self._name(info)
                if name in self.adopted:
                    own.add(gid)
                    continue
                first_seen = self.unnamed.setdefault(gid, time.monotonic())
                if "_UNKNOWN_" in name and time.monotonic() - first_seen < self.NAME_WAIT_S:
                    self.next_check = time.monotonic() + 0.1  # look again soon, for its name
                    continue
                if "_UNKNOWN_" in name:
                    name = "a node that discovery does not name"
                return f"{topic} (publisher of node {name}, not this run's)"
        return None


class TeamStopWatch:
    """``cmas run``'s part in the team-wide stop (:mod:`cmas_common.team_stop`): it hears
    ``/cmas/stop`` (the run then ends ``stopped``: every agent has sent its robot a zero command and
    decides nothing more) and sends it on once, as each agent does (:mod:`cmas_common.team_stop`);
    its publisher, up from before the start, also has the recorder subscribe to the topic then, so
    a stop sent later from any host is recorded."""

    def __init__(self, node):
        self.publisher = node.create_publisher(Empty, TEAM_STOP_TOPIC, TEAM_STOP_QOS)
        self.heard = 0
        node.create_subscription(Empty, TEAM_STOP_TOPIC, self._on_stop, TEAM_STOP_QOS)

    def _on_stop(self, _msg: Empty) -> None:
        if not self.heard:
            print(f"run: team stop on {TEAM_STOP_TOPIC}: every agent stops its robot; ending the run", flush=True)
            self.publisher.publish(Empty())
        self.heard += 1

    def outcome(self) -> Outcome | None:
        """The run's :class:`Outcome` once a stop was heard, else None."""
        if not self.heard:
            return None
        return Outcome(Ending.STOPPED, f"the team was stopped on {TEAM_STOP_TOPIC} before the mission's end")


def ask_ready(executor, waiting: dict, answer_wait: float) -> dict[str, str]:
    """Ask each node of ``waiting`` (name -> its ``~/ready`` Trigger client) once whether its
    writers and readers are matched; remove those that are from ``waiting``; return what the
    others answered (or why they did not)."""
    answers = {}
    for name, client in list(waiting.items()):
        if not client.service_is_ready():
            answers[name] = "no ~/ready service yet"
            continue
        future = client.call_async(Trigger.Request())
        spin_until_future_complete(executor, future, answer_wait)
        if future.done() and future.result().success:
            del waiting[name]
        else:
            answers[name] = future.result().message if future.done() else "no answer"
    return answers


def start_simulation(executor, start_client, children, timeout: float, ready_clients=()) -> None:
    """Once every node in ``ready_clients`` ((name, ``~/ready`` client) pairs) says its writers and
    readers are matched (:mod:`cmas_common.readiness`), ask the simulator to start until it agrees
    (it refuses while a writer-reader pair of its own topics is still matching). Nothing is sent
    before: with volatile topics, a message sent to a reader not yet matched would be lost."""
    deadline = time.monotonic() + timeout
    waiting = dict(ready_clients)
    while True:
        check_alive(children)
        answers = ask_ready(executor, waiting, answer_wait=10.0)
        if not waiting:
            future = start_client.call_async(Trigger.Request())
            spin_until_future_complete(executor, future, 10.0)
            if future.done() and future.result().success:
                return
            answers["/simulator"] = future.result().message if future.done() else "no answer"
        if time.monotonic() > deadline:
            said = "; ".join(f"{name}: {answer}" for name, answer in answers.items())
            raise RunError(f"the simulator did not start within {timeout:g} s: {said}")
        spin_once(executor, 0.1)


def supervise(
    executor,
    children,
    simulator: Child,
    duration: float,
    progress: dict,
    show: bool,
    meter: CpuMeter,
    watch: PublisherWatch | None = None,
    faults: Faults | None = None,
    team_stop: TeamStopWatch | None = None,
) -> Outcome:
    """Spin until the simulator finishes; return its :class:`Outcome`: complete, died (with the
    death notice), contaminated (naming the intruder) or stopped (``team_stop`` heard a stop).
    Reads ``meter`` every turn, so the simulator's CPU up to its exit is counted; asks ``watch``
    for a publisher that is not the run's own about once a second. ``faults`` (scheduled kills,
    restarts) are applied every turn at the runner's clock ``progress["t"]``; a dead agent it
    restarts does not end the run."""
    started = time.monotonic()
    bar = None
    if show:
        bar = tqdm(
            total=round(duration, 2),
            unit="sim s",
            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]",
        )
    next_read = 0.0
    try:
        while True:
            spin_once(executor, 0.1 if show else 0.25)
            if faults is None or time.monotonic() >= next_read:  # a fault run hears the states: one turn each
                meter.read()
                next_read = time.monotonic() + 0.05
            if bar is not None:
                bar.update(round(min(progress["t"], duration) - bar.n, 2))
            intruder = watch.foreign() if watch is not None else None
            if intruder is not None:
                return Outcome(Ending.CONTAMINATED, intruder)
            stopped = team_stop.outcome() if team_stop is not None else None
            if stopped is not None:
                return stopped
            if faults is not None:
                faults.apply(children, progress["t"], watch)
            if simulator.process.poll() is not None:
                if simulator.process.returncode == 0 or teardown_timed_out(simulator):
                    return COMPLETE
                return Outcome(
                    Ending.DIED,
                    death_notice(simulator, f"{time.monotonic() - started:.1f} s after the start"),
                    simulator.name,
                )
            for child in children:
                if child is not simulator and not child.replaced and child.process.poll() is not None:
                    return Outcome(
                        Ending.DIED,
                        death_notice(child, f"{time.monotonic() - started:.1f} s after the start"),
                        child.name,
                    )
    finally:
        if bar is not None:
            bar.close()
