"""The recorder node: records topics of the running system to a rosbag2-style MCAP bag folder.

``python -m cmas_tools.bag.recorder_node --ros-args -p output:=runs/bag`` (console script ``recorder``).

Parameters
----------
output : string
    The bag folder to create (must not exist or be empty). Empty: ``rosbag2_YYYY_MM_DD-HH_MM_SS``
    in the working directory, as ``ros2 bag record`` names it.
topics : string array
    Topics to record, exactly these (relative names are resolved in the node's namespace). ``['']``
    (the default): every topic discovered, looked for every 0.5 s, except ``exclude`` and hidden
    topics (a name part starting with ``_``). ``/clock`` is recorded like any other topic.
exclude : string array
    Topics not to record when ``topics`` is empty. Default ``['/parameter_events']``: parameter
    changes are noise for a run's analysis. ``/rosout`` is recorded (the run's log, as
    ``ros2 bag record -a`` does).
stats_file : string
    If set, on shutdown a JSON file ``{topic: messages recorded}`` is written there (atomically).
drain_ignores : string array
    Topics whose writers outlive the run (robots outside cmas keep publishing odometry): still
    recorded, but the drain after the stop signal does not wait for them to fall silent.

Each is declared from :data:`PARAMETERS` with its description (``ros2 param describe``), statically
typed (a single string for a list is refused) and read-only.

Each topic is subscribed raw (the CDR bytes are written untouched) once a publisher for it is
seen, with the QoS rosbag2 requests for the publishers present then: reliable unless some
publisher offers only best effort, transient-local if every publisher is (latched messages are
then recorded too), KEEP_LAST 10000.
The publishers' offered QoS and the type hash (``get_publishers_info_by_topic``) go into the
channel metadata. ``log_time`` is the DDS receive timestamp and ``publish_time`` the source
timestamp (system time, ns) from the message info; simulated time is in the recorded ``/clock``.

The bag is finalized on SIGINT and SIGTERM (``main`` installs handlers for both), on an external
``rclpy`` shutdown, and on :meth:`RecorderNode.close` / ``destroy_node`` (in-process use).
"""

from __future__ import annotations

import inspect
import sys
import time
from array import array

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from std_srvs.srv import Trigger

from cmas_common.atomic import write_json_atomic
from cmas_common.declaration import declare
from cmas_common.parameters import ParameterSpec, Table
from cmas_common.runner import Managed, run_node
from cmas_tools.bag.msg_definitions import DefinitionNotFound, type_hash
from cmas_tools.bag.reader import BagError, message_class
from cmas_tools.bag.writer import BagWriter, offered_qos_yaml

DISCOVERY_PERIOD_S = 0.5
SUBSCRIPTION_DEPTH = 10_000
DEFAULT_EXCLUDE = ["/parameter_events"]


def qos_to_dict(profile: QoSProfile) -> dict:
    """One offered QoS profile in rosbag2's YAML form (policy names, ``{sec, nsec}`` durations)."""

    def duration(value) -> dict:
        sec, nsec = divmod(value.nanoseconds, 1_000_000_000)
        return {"sec": sec, "nsec": nsec}

    return {
        "history": profile.history.name.lower(),
        "depth": profile.depth,
        "reliability": profile.reliability.name.lower(),
        "durability": profile.durability.name.lower(),
        "deadline": duration(profile.deadline),
        "lifespan": duration(profile.lifespan),
        "liveliness": profile.liveliness.name.lower(),
        "liveliness_lease_duration": duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": profile.avoid_ros_namespace_conventions,
    }


def subscription_qos(offered: list[QoSProfile]) -> QoSProfile:
    """The QoS to request so every publisher matches (rosbag2's ``adapt_request_to_offers``)."""
    all_reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    all_transient = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=SUBSCRIPTION_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if all_reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if all_transient else DurabilityPolicy.VOLATILE,
    )


def is_hidden(topic: str) -> bool:
    return any(part.startswith("_") for part in topic.split("/"))


class _TopicCallback:
    """Raw subscription callback of one topic, taking ``(cdr_bytes, message_info)``.

    Declares a two-argument signature, so rclpy passes the message info. rclpy 7.1.6's
    SingleThreadedExecutor calls ``cb(msg, info)``, but its EventsExecutor calls ``cb((msg, info))``
    (``events_executor.cpp``, ``HandleSubscriptionReady``); both forms are accepted.
    """

    __signature__ = inspect.Signature(
        [
            inspect.Parameter("message", inspect.Parameter.POSITIONAL_ONLY),
            inspect.Parameter("message_info", inspect.Parameter.POSITIONAL_ONLY),
        ]
    )

    #: how many recent (sequence number, send time) pairs are remembered per topic, to drop a
    #: message delivered twice; above the publishers' history depth (cmas_common.qos.PUBLISHED_QOS)
    REMEMBERED = 4096

    def __init__(self, topic: str, writer: BagWriter):
        self.topic = topic
        self.writer = writer
        # The memory is out of the garbage collector's walk: one int per pair, in a dict of ints
        # (never tracked) and a ring of two arrays. A deque and a set of tuples were walked item
        # by item in every full collection: 3.3 M items at 100 robots, a 70 ms pause mid-run.
        self.seen: dict[int, None] = {}
        self.ring_sequence = array("Q", bytes(8 * self.REMEMBERED))
        self.ring_sent = array("Q", bytes(8 * self.REMEMBERED))
        self.ring_next = 0
        self.duplicates = 0

    def __call__(self, *args) -> None:
        data, info = args[0] if len(args) == 1 else args
        if self.writer.closed:
            return
        received = info.get("received_timestamp") or time.time_ns()
        sent = info.get("source_timestamp") or received
        sequence = info.get("publication_sequence_number") or 0
        # A transient-local writer replays its history to a reader that matches again (after a
        # liveliness loss on a starved machine): the same sample, same sequence and send time.
        key = sequence << 64 | sent
        if key in self.seen:
            self.duplicates += 1
            return
        k = self.ring_next
        if len(self.seen) == self.REMEMBERED:  # forget the oldest
            del self.seen[self.ring_sequence[k] << 64 | self.ring_sent[k]]
        self.ring_sequence[k], self.ring_sent[k] = sequence, sent
        self.ring_next = (k + 1) % self.REMEMBERED
        self.seen[key] = None
        self.writer.write(self.topic, data, received, sent, sequence=sequence)


#: The recorder's parameters (:mod:`cmas_common.parameters`; the module docstring says more).
PARAMETERS: Table = (
    ParameterSpec("output", "", "the bag folder to create, absent or empty (empty: rosbag2_<date>-<time> here)"),
    ParameterSpec("topics", [""], "exactly these topics ([''] : every topic discovered but exclude and hidden ones)"),
    ParameterSpec("exclude", DEFAULT_EXCLUDE, "topics not recorded when topics is [''] "),
    ParameterSpec("stats_file", "", "the JSON {topic: messages recorded} written at the end (empty: none)"),
    ParameterSpec(
        "drain_ignores", [""], "topics recorded whose writers outlive the run: the drain does not wait for them"
    ),
)


class RecorderNode(Managed, Node):
    """Records topics to a bag folder; see the module docstring for parameters and behaviour."""

    def __init__(self, **node_kwargs):
        super().__init__("recorder", **node_kwargs)
        try:
            p = declare(self, PARAMETERS)
            output = p["output"] or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
            self.requested_topics = [self._absolute(t) for t in p["topics"] if t]
            self.exclude = {self._absolute(t) for t in p["exclude"] if t}
            self.stats_file = p["stats_file"]
            self.drain_ignores = {self._absolute(t) for t in p["drain_ignores"] if t}
            self.writer = BagWriter(output)
        except (OSError, ValueError):  # a bad parameter or output folder: no half-built node left behind
            super().destroy_node()
            raise
        self._subscribed: dict[str, Subscription] = {}
        self._skipped: set[str] = set()  # topics reported as unrecordable (logged once)
        self._closed = False
        # Discovery runs on the steady clock: under use_sim_time it must not wait for /clock.
        self._timer = self.create_timer(DISCOVERY_PERIOD_S, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))
        what = ", ".join(self.requested_topics) if self.requested_topics else "every topic"
        self.get_logger().info(f"recording {what} to {self.writer.folder}")
        self.create_service(Trigger, "~/ready", self._on_ready)
        self.poll()

    def _on_ready(self, request, response):
        """``~/ready``: every requested topic subscribed and matched with at least one writer."""
        self.poll()
        missing = [f"{t} (not subscribed yet)" for t in self.requested_topics if t not in self._subscribed]
        missing += [f"{t} (no writer matched)" for t, s in self._subscribed.items() if s.get_publisher_count() < 1]
        response.success = not missing
        response.message = "matched" if not missing else "not matched yet: " + ", ".join(missing)
        return response

    # -- parameters ------------------------------------------------------------------------

    def _absolute(self, topic: str) -> str:
        return topic if topic.startswith("/") else self.resolve_topic_name(topic)

    # -- discovery -------------------------------------------------------------------------

    def wanted(self, topic: str) -> bool:
        """Whether ``topic`` (absolute) is to be recorded."""
        if self.requested_topics:
            return topic in self.requested_topics
        return topic not in self.exclude and not is_hidden(topic)

    def poll(self) -> None:
        """Subscribe to every wanted topic that has appeared; push finished chunks to disk."""
        if self._closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subscribed or topic in self._skipped or not self.wanted(topic):
                continue
            if len(types) != 1:
                self._skip(topic, f"it has {len(types)} types ({', '.join(types)})")
                continue
            self._subscribe(topic, types[0])
        self.writer.flush()

    def _skip(self, topic: str, reason: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {reason}")

    def _subscribe(self, topic: str, type_name: str) -> None:
        publishers = self.get_publishers_info_by_topic(topic)
        if not publishers:
            return  # only subscribers so far: wait for a publisher and its QoS
        try:
            msg_type = message_class(type_name)
            hashes = [str(p.topic_type_hash) for p in publishers if str(p.topic_type_hash).startswith("RIHS")]
            topic_hash = hashes[0] if hashes else type_hash(type_name)
            offered = [p.qos_profile for p in publishers]
            self.writer.add_topic(topic, type_name, offered_qos_yaml([qos_to_dict(q) for q in offered]), topic_hash)
        except (BagError, DefinitionNotFound, ValueError) as exc:
            self._skip(topic, str(exc))
            return
        callback = _TopicCallback(topic, self.writer)
        self._subscribed[topic] = self.create_subscription(
            msg_type, topic, callback, subscription_qos(offered), raw=True
        )
        self.get_logger().info(f"recording {topic} [{type_name}]")

    # -- results and shutdown --------------------------------------------------------------

    @property
    def counts(self) -> dict[str, int]:
        """Messages recorded so far, per subscribed topic."""
        return self.writer.counts

    @property
    def recorded_topics(self) -> list[str]:
        return list(self._subscribed)

    def close(self) -> None:
        """Stop recording, finalize the bag and write ``stats_file``. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for subscription in self._subscribed.values():
            self.destroy_subscription(subscription)
        self.destroy_timer(self._timer)
        self.writer.close()
        if self.stats_file:
            write_json_atomic(self.stats_file, self.writer.counts)
        total = sum(self.writer.counts.values())
        self.get_logger().info(f"bag {self.writer.folder} closed: {total} messages on {len(self._subscribed)} topics")

    #: after the stop signal, keep taking what DDS delivers until nothing came for this long
    #: (``cmas_common.runner.drain``): a recorder behind its publishers must catch up
    drain_seconds = 0.5

    def activity(self) -> int:
        """Messages written so far on the topics the drain after the stop waits for (all but
        ``drain_ignores``)."""
        return sum(n for topic, n in self.writer.counts.items() if topic not in self.drain_ignores)

    def finish(self) -> None:
        self.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; ``argv`` like ``sys.argv`` (ROS args after ``--ros-args``).

    After the signal it keeps taking, for ``drain_seconds``, what DDS already delivered, then
    finalizes the bag (:meth:`RecorderNode.finish`). Exit 0, or 1 for a bad output folder or
    parameter, or an unwritable ``stats_file`` (the bag itself is closed first).
    """
    return run_node(RecorderNode, argv)


if __name__ == "__main__":
    sys.exit(main())
