"""The live view: a run's ROS topics served over the Foxglove WebSocket protocol (foxglove-sdk).

``cmas run --foxglove`` and ``cmas replay --foxglove`` start this node as one more process. It
finds the topics of the ROS graph as the recorder does (every ``DISCOVERY_PERIOD_S``; hidden
topics and ``/parameter_events``, ``/rosout`` left out), subscribes to each *raw* (the CDR bytes,
never deserialized) with a QoS every publisher matches, and logs those bytes, as they came, to a
foxglove-sdk channel of the same topic: message encoding ``cdr``, schema encoding ``ros2msg``,
schema name the ROS type (``nav_msgs/msg/Odometry``) and text the full definition rosbag2 writes
(:func:`cmas_tools.bag.msg_definitions.full_definition`), exactly as the bag's channels have
them. So Foxglove (or Lichtblick) decodes every topic (odometry, commands, states, tracking
errors, the viz node's paths and markers) without a ROS install, and ``docs/foxglove-layout.json``
shows the mission live. The server is foxglove-sdk's own (``foxglove.start_server``), not a
home-made one, on its own :class:`foxglove.Context`.

A transient-local topic (``/tf_static``, each robot's ``robot_description``: sent once, kept by
their publishers for readers that join late) is latched here too: the bridge keeps its last
:data:`LATCHED_KEPT` messages and logs them again to the channel whenever a client subscribes to
it, so a viewer that connects after the start still gets the robots' models and static frames.

Parameters: ``host`` (default ``127.0.0.1``: reachable from this machine only; another address
only when named), ``port`` (default 8765; 0 picks a free one, logged), ``topics`` (only these;
default every topic found). A port in use or foxglove-sdk missing is one line
(``ValueError``/``OSError``: the runner's configuration error).
"""

from __future__ import annotations

import collections
import errno
import socket
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy

from cmas_common.declaration import declare
from cmas_common.parameters import ParameterSpec, Table
from cmas_common.runner import Managed, run_node
from cmas_tools.bag.msg_definitions import DefinitionNotFound, full_definition
from cmas_tools.bag.reader import BagError, message_class
from cmas_tools.bag.recorder_node import is_hidden, subscription_qos
from cmas_tools.launch.processes import Child, spawn

#: How often the node looks for new topics (s, steady clock).
DISCOVERY_PERIOD_S = 0.5
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: Topics never served: ROS's own bookkeeping.
IGNORED = ("/parameter_events", "/rosout")
#: The messages of a transient-local topic kept for a client that subscribes later (its
#: publishers' whole history: /tf_static has one message per publisher, a description one).
LATCHED_KEPT = 16


def import_foxglove():
    """The foxglove-sdk module, or one line saying it is missing (``OSError``)."""
    try:
        import foxglove  # noqa: PLC0415 (optional: only the live view needs it)
    except ImportError:
        raise OSError(
            "the live view needs the foxglove-sdk package, which is not installed (pip install foxglove-sdk)"
        ) from None
    return foxglove


class LatchedReplay:
    """A foxglove-sdk server listener: when a client subscribes to a channel of a transient-local
    topic, the messages kept of it (``latched``: channel id -> (the channel, a deque of its
    messages' bytes)) are logged to that client again (``sink_id``: the client's own, so nobody
    else gets them twice)."""

    def __init__(self, latched: dict[int, tuple[Any, collections.deque[bytes]]]):
        self.latched = latched

    def on_subscribe(self, client, channel) -> None:
        if channel.id in self.latched:
            kept_channel, kept = self.latched[channel.id]
            for data in list(kept):
                kept_channel.log(data, log_time=time.time_ns(), sink_id=client.id)


def start_foxglove_server(foxglove, context, host: str, port: int, name: str = "cmas", listener=None):
    """``foxglove.start_server`` on ``host``:``port`` (with ``listener``, a server listener); a
    port in use is one ``OSError`` line."""
    try:
        return foxglove.start_server(name=name, host=host, port=port, context=context, server_listener=listener)
    except Exception as exc:  # the SDK raises its own error type for a bind failure
        text = str(exc)
        if "in use" in text.lower() or "address" in text.lower():
            raise OSError(f"foxglove: cannot listen on {host}:{port}: the port is in use ({text})") from None
        raise OSError(f"foxglove: cannot start the server on {host}:{port}: {text}") from None


#: The bridge's parameters (:mod:`cmas_common.parameters`).
PARAMETERS: Table = (
    ParameterSpec("host", DEFAULT_HOST, "the address to listen on (127.0.0.1: this machine only)"),
    ParameterSpec("port", DEFAULT_PORT, "the WebSocket port (0: any free one, logged)", range=(0, 65535)),
    ParameterSpec("topics", [""], "only these topics ([''] : every topic found)"),
)


class FoxgloveBridge(Managed, Node):
    """Serves every ROS topic it finds (or ``topics``) on a foxglove-sdk WebSocket server."""

    def __init__(self, **kwargs):
        super().__init__("foxglove_bridge", **kwargs)
        p = declare(self, PARAMETERS)
        self.host, self.port = p["host"], p["port"]
        self.wanted = {t for t in p["topics"] if t}
        self.foxglove = import_foxglove()
        self.fox_context = self.foxglove.Context()
        # channel id -> (the channel, the last messages of its transient-local topic)
        self.latched: dict[int, tuple[Any, collections.deque[bytes]]] = {}
        self.server = start_foxglove_server(
            self.foxglove, self.fox_context, self.host, self.port, listener=LatchedReplay(self.latched)
        )
        self.channels: dict[str, Any] = {}
        self.subscriptions_by_topic: dict[str, Any] = {}
        self.forwarded = 0
        self.skipped: set[str] = set()
        self.get_logger().info(
            f"foxglove live view on ws://{self.host}:{self.server.port} (foxglove-sdk; open it in Foxglove or Lichtblick)"
        )
        print(f"foxglove: ws://{self.host}:{self.server.port}", flush=True)
        self.poll()
        self.create_timer(DISCOVERY_PERIOD_S, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def serves(self, topic: str) -> bool:
        if self.wanted:
            return topic in self.wanted
        return topic not in IGNORED and not is_hidden(topic)

    def poll(self) -> None:
        """Serve every new topic of the graph that has a publisher."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.channels or topic in self.skipped or not self.serves(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            type_name = types[0]
            try:
                definition = full_definition(type_name)
                msg_type = message_class(type_name)
            except (DefinitionNotFound, BagError, ValueError) as exc:
                self.skipped.add(topic)
                self.get_logger().warn(f"not serving {topic} [{type_name}]: {exc}")
                continue
            schema = self.foxglove.Schema(name=type_name, encoding="ros2msg", data=definition.encode())
            channel = self.foxglove.Channel(topic, message_encoding="cdr", schema=schema, context=self.fox_context)
            self.channels[topic] = channel
            qos = subscription_qos([p.qos_profile for p in publishers])
            kept: collections.deque[bytes] | None = None
            if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
                kept = collections.deque(maxlen=LATCHED_KEPT)
                self.latched[channel.id()] = (channel, kept)

            def forward(data: bytes, channel=channel, kept=kept) -> None:
                data = bytes(data)
                if kept is not None:
                    kept.append(data)
                if channel.has_sinks():
                    channel.log(data, log_time=time.time_ns())
                    self.forwarded += 1

            self.subscriptions_by_topic[topic] = self.create_subscription(msg_type, topic, forward, qos, raw=True)
            self.get_logger().info(f"serving {topic} [{type_name}]")

    def finish(self) -> None:
        self.get_logger().info(
            f"foxglove live view: {self.forwarded} messages forwarded on {len(self.channels)} topics"
        )
        self.server.stop()


def main(argv: list[str] | None = None) -> int:
    return run_node(FoxgloveBridge, argv)


if __name__ == "__main__":
    sys.exit(main())


def bridge_parameters(host: str, port: int) -> dict:
    """The bridge node's ``ros__parameters`` for a ``--params-file`` (its node name: ``/foxglove_bridge``)."""
    return {"host": host, "port": int(port)}


def preflight(host: str, port: int) -> None:
    """Before anything is spawned: foxglove-sdk installed and ``host``:``port`` free to listen on,
    or one ``OSError`` line saying which (port 0: any free port, nothing to check)."""
    import_foxglove()
    if port == 0:
        return
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds
            probe.bind((host, port))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise OSError(f"port {port} on {host} is in use (choose another with --foxglove-port)") from None
        raise OSError(f"cannot listen on {host}:{port}: {exc.strerror}") from None


def spawn_bridge(params_file: Path, logs: Path, env: dict, log_name: str | None = None) -> Child:
    """The bridge as a child process of ``cmas run`` or ``cmas replay`` (its parameters under
    ``/foxglove_bridge`` in ``params_file``), stopped with the agents."""
    child = spawn("foxglove", "cmas_tools.live.foxglove_bridge", "/", params_file, logs, env, log_name=log_name)
    child.nodes = ("/foxglove_bridge",)
    return child
