"""The visualisation node: each robot's path and markers of the team, for RViz and Foxglove.

``python -m cmas_sim.viz_node --ros-args --params-file FILE`` (node name ``cmas_viz``). It only
listens to what the agents publish, so it works the same during ``cmas run`` and ``cmas replay``:

- subscribes ``/<robot>/state`` (cmas_msgs/AgentState) of every robot and the leader's
  ``/<leader>/tracking_error`` (cmas_msgs/TrackingError, for the reference);
- publishes ``/<robot>/path`` (nav_msgs/Path: the poses so far, one every ``path_min_step`` m)
  and ``/cmas/markers`` (visualization_msgs/MarkerArray, namespaces ``robots`` (an arrow per
  robot), ``labels``, ``reference`` (the reference so far, a line, and its current point) and
  ``graph`` (an arrow from each agent to each agent that hears it)), every ``1/publish_rate`` s
  of wall time. All in the frame ``world_frame``: set RViz's fixed frame to it (no TF needed).

Parameters: ``robots`` (ids; empty: every ``/<id>/state`` topic seen, looked for each second),
``leader`` (id, default ``leader``), ``edges`` (``"source>hearer"`` strings), ``world_frame``,
``publish_rate`` (Hz, default 10), ``path_min_step`` (m, default 0.01), ``path_max_poses``
(default 5000; older poses are dropped): the table :data:`PARAMETERS`. ``cmas run`` gives them
from the scenario (``edges``: :func:`viz_edges` of ``Scenario.graph_edges``), and ``cmas replay``
from the bag's scenario (``cmas_tools.launch.parameters.viz_parameters``); a bag without its
scenario gets the robots of its topics (:func:`viz_parameters_from_topics`).
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Iterable

from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.publisher import Publisher
from visualization_msgs.msg import Marker, MarkerArray

from cmas_common.declaration import declare
from cmas_common.parameters import ParameterSpec, Table
from cmas_common.qos import DATA_QOS
from cmas_common.runner import Managed, run_node
from cmas_msgs.msg import AgentState, TrackingError

PALETTE = [
    (0.84, 0.15, 0.16),
    (0.12, 0.47, 0.71),
    (0.17, 0.63, 0.17),
    (1.0, 0.5, 0.05),
    (0.58, 0.4, 0.74),
    (0.55, 0.34, 0.29),
    (0.89, 0.47, 0.76),
    (0.5, 0.5, 0.5),
    (0.74, 0.74, 0.13),
    (0.09, 0.75, 0.81),
]


def viz_parameters_from_topics(topics: list[str]) -> dict:
    """Parameters from topic names alone (a bag without its run description): no graph edges."""
    robots = sorted(t.split("/")[1] for t in topics if t.count("/") == 2 and t.endswith("/state"))
    leaders = [r for r in robots if f"/{r}/tracking_error" in topics]
    leader = leaders[0] if leaders else (robots[0] if robots else "leader")
    return {
        "robots": [leader] + [r for r in robots if r != leader],
        "leader": leader,
        "edges": [""],
        "world_frame": "world",
    }


#: The viz node's parameters (:mod:`cmas_common.parameters`).
PARAMETERS: Table = (
    ParameterSpec("robots", [""], "the robots drawn ([''] : every /<id>/state topic seen, looked for each second)"),
    ParameterSpec("leader", "leader", "the leader's id (its tracking_error gives the reference)"),
    ParameterSpec("edges", [""], "the graph's edges as 'source>hearer' ([''] : none)"),
    ParameterSpec("world_frame", "world", "the frame of every path and marker (RViz's fixed frame)"),
    ParameterSpec(
        "publish_rate", 10.0, "paths and markers published per second of wall time (positive)", "Hz", (0.0, math.inf)
    ),
    ParameterSpec("path_min_step", 0.01, "a path's next pose at least this far from its last", "m", (0.0, math.inf)),
    ParameterSpec("path_max_poses", 5000, "poses kept per path (older ones dropped)", range=(1, 2**31 - 1)),
)


def viz_edges(edges: Iterable[tuple[str, str]]) -> list[str]:
    """The ``edges`` parameter of the graph's edges (source, hearer)."""
    return [f"{source}>{hearer}" for source, hearer in edges] or [""]


class VizNode(Managed, Node):
    def __init__(self, **kwargs):
        super().__init__("cmas_viz", **kwargs)
        p = declare(self, PARAMETERS)
        self.robots: list[str] = [r for r in p["robots"] if r]
        self.leader = p["leader"]
        self.edges = [tuple(e.split(">", 1)) for e in p["edges"] if ">" in e]
        self.frame = p["world_frame"]
        rate = p["publish_rate"]
        self.min_step = p["path_min_step"]
        self.max_poses = p["path_max_poses"]
        if rate <= 0:
            raise ValueError(f"publish_rate: expected a positive rate in Hz, got {rate}")

        self.qos = DATA_QOS
        self.latest: dict[str, AgentState] = {}  # robot -> last AgentState
        self.paths: dict[str, Path] = {}  # robot -> nav_msgs/Path
        self.path_pubs: dict[str, Publisher] = {}
        self.reference: list[tuple[float, float]] = []
        self.reference_now = None
        self.marker_pub = self.create_publisher(MarkerArray, "/cmas/markers", DATA_QOS)
        self._tracked: set[str] = set()
        for robot in self.robots:
            self._track(robot)
        self._track_reference(self.leader)
        steady = Clock(clock_type=ClockType.STEADY_TIME)  # draw even when /clock stops (a finished replay)
        self.create_timer(1.0 / rate, self.publish, clock=steady)
        if not self.robots:
            self.create_timer(1.0, self._discover, clock=steady)
        self.get_logger().info(
            f"visualising {', '.join(self.robots) or 'every /<robot>/state topic'} in frame "
            f"'{self.frame}' ({len(self.edges)} graph edges)"
        )

    # -- subscriptions --------------------------------------------------------------------------
    def _track(self, robot: str) -> None:
        if robot in self._tracked:
            return
        self._tracked.add(robot)
        if robot not in self.robots:
            self.robots.append(robot)
        path = Path()
        path.header.frame_id = self.frame
        self.paths[robot] = path
        self.path_pubs[robot] = self.create_publisher(Path, f"/{robot}/path", self.qos)
        self.create_subscription(AgentState, f"/{robot}/state", functools.partial(self.on_state, robot), self.qos)

    def _track_reference(self, leader: str) -> None:
        self.create_subscription(TrackingError, f"/{leader}/tracking_error", self.on_tracking_error, self.qos)

    def _discover(self) -> None:
        for topic, _ in self.get_topic_names_and_types():
            parts = topic.split("/")
            if len(parts) == 3 and parts[2] == "state" and parts[1] not in self._tracked:
                self._track(parts[1])

    def on_state(self, robot: str, msg) -> None:
        if not (math.isfinite(msg.x) and math.isfinite(msg.y) and math.isfinite(msg.heading)):
            return
        if self.latest and msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec < _ns(self.latest.get(robot)):
            self._restart()  # time went backwards: a replay started again
        self.latest[robot] = msg
        path = self.paths[robot]
        last = path.poses[-1].pose.position if path.poses else None
        if last is None or math.hypot(msg.x - last.x, msg.y - last.y) >= self.min_step:
            pose = PoseStamped()
            pose.header.stamp, pose.header.frame_id = msg.header.stamp, self.frame
            pose.pose.position.x, pose.pose.position.y = msg.x, msg.y
            pose.pose.orientation.z, pose.pose.orientation.w = math.sin(msg.heading / 2), math.cos(msg.heading / 2)
            path.poses.append(pose)
            if len(path.poses) > self.max_poses:
                del path.poses[: len(path.poses) - self.max_poses]
        path.header.stamp = msg.header.stamp

    def on_tracking_error(self, msg) -> None:
        self.reference_now = msg
        if (
            not self.reference
            or math.hypot(msg.x_ref - self.reference[-1][0], msg.y_ref - self.reference[-1][1]) >= self.min_step
        ):
            self.reference.append((msg.x_ref, msg.y_ref))
            if len(self.reference) > self.max_poses:
                del self.reference[: len(self.reference) - self.max_poses]

    def _restart(self) -> None:
        for path in self.paths.values():
            path.poses.clear()
        self.reference.clear()
        self.latest.clear()

    # -- drawing --------------------------------------------------------------------------------
    def publish(self) -> None:
        for robot, pub in self.path_pubs.items():
            if self.paths[robot].poses:
                pub.publish(self.paths[robot])
        markers = MarkerArray()
        markers.markers = self.markers()
        if markers.markers:
            self.marker_pub.publish(markers)

    def markers(self) -> list:
        out = []
        stamp = max(
            (m.header.stamp for m in self.latest.values()), key=lambda s: s.sec * 10**9 + s.nanosec, default=None
        )

        def marker(ns, mid, kind, color, scale):
            m = Marker()
            m.header.frame_id = self.frame
            if stamp is not None:
                m.header.stamp = stamp
            m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
            m.color.r, m.color.g, m.color.b = color
            m.color.a = 1.0
            m.scale.x, m.scale.y, m.scale.z = scale
            m.pose.orientation.w = 1.0
            return m

        for k, robot in enumerate(self.robots):
            state = self.latest.get(robot)
            if state is None:
                continue
            color = PALETTE[k % len(PALETTE)]
            arrow = marker("robots", k, Marker.ARROW, color, (0.3, 0.07, 0.07))
            arrow.pose.position.x, arrow.pose.position.y = state.x, state.y
            arrow.pose.orientation.z, arrow.pose.orientation.w = (
                math.sin(state.heading / 2),
                math.cos(state.heading / 2),
            )
            if not state.healthy:
                arrow.color.a = 0.4
            out.append(arrow)
            label = marker("labels", k, Marker.TEXT_VIEW_FACING, color, (0.0, 0.0, 0.15))
            label.pose.position.x, label.pose.position.y, label.pose.position.z = state.x, state.y + 0.2, 0.1
            label.text = robot if state.healthy else f"{robot} ({state.status})"
            out.append(label)
        if len(self.reference) >= 2:
            line = marker("reference", 0, Marker.LINE_STRIP, (0.1, 0.1, 0.1), (0.015, 0.0, 0.0))
            line.points = [Point(x=x, y=y, z=0.0) for x, y in self.reference]
            out.append(line)
        if self.reference_now is not None:
            dot = marker("reference", 1, Marker.SPHERE, (0.1, 0.1, 0.1), (0.08, 0.08, 0.08))
            dot.pose.position.x, dot.pose.position.y = self.reference_now.x_ref, self.reference_now.y_ref
            out.append(dot)
        for k, (source, hearer) in enumerate(self.edges):
            a, b = self.latest.get(source), self.latest.get(hearer)
            if a is None or b is None:
                continue
            edge = marker("graph", k, Marker.ARROW, (0.45, 0.45, 0.45), (0.02, 0.05, 0.08))
            edge.color.a = 0.6
            edge.points = [Point(x=a.x, y=a.y, z=0.0), Point(x=b.x, y=b.y, z=0.0)]
            out.append(edge)
        return out


def _ns(msg) -> int:
    if msg is None:
        return -1
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def main(argv: list[str] | None = None) -> int:
    return run_node(VizNode, argv)


if __name__ == "__main__":
    sys.exit(main())
