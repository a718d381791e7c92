"""The optional sections of a scenario that refine the mission it has (ROS-free): ``external:``
(robots outside cmas), ``faults:``, ``graph_schedule:`` and ``network:``. Each ``with_*`` takes the scenario read so far
and returns it with its section; :mod:`cmas_tools.scenario` documents the keys."""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from cmas_common.agent_parameters import CMD_VEL_TYPES
from cmas_common.fields import Fields
from cmas_common.impairments import NetworkSpec, least_neighbour_timeout
from cmas_follower.graph import CommunicationGraph
from cmas_follower.topology import GraphSchedule
from cmas_tools.scenario_fields import MAX_ANGLE, MAX_COORDINATE, MAX_DURATION, MAX_WAIT, ScenarioError

if TYPE_CHECKING:
    from cmas_tools.scenario import FollowerSpec, LeaderSpec, Scenario


@dataclass(frozen=True)
class Fault:
    """One scheduled fault of a scenario's ``faults:`` (simulated s): ``kill`` the agent process of
    ``robot`` at ``at``, or ``silence`` the edge ``source`` -> ``target`` during [``start``, ``end``)."""

    kind: str  # "kill" or "silence"
    robot: str = ""
    at: float = 0.0
    source: str = ""
    target: str = ""
    start: float = 0.0
    end: float = 0.0

    def describe(self) -> str:
        if self.kind == "kill":
            return f"kill {self.robot} at {self.at:g} s"
        return f"silence {self.source} -> {self.target} from {self.start:g} s to {self.end:g} s"


@dataclass(frozen=True)
class ExternalRobot:
    """How an agent reaches one robot outside cmas (``external.robots.<id>``): the robot's
    ``namespace`` (default: its id), its odometry and command topics in it (``odom``, ``cmd_vel``,
    as a TurtleBot3 or a Gazebo diff-drive names them; an absolute name is used as it is), and
    ``odom_origin``, the pose (x, y, yaw) of its odometry frame ``<robot>/odom`` in the world frame:
    its scenario pose by default (a real robot's odometry starts at zero where it stands), [0, 0, 0]
    for odometry already in the world frame; ``cmd_vel_type``, the message its driver takes on
    ``cmd_vel`` (``Twist``, or ``TwistStamped`` as ROS 2 Jazzy's diff_drive_controller)."""

    namespace: str
    odom: str
    cmd_vel: str
    odom_origin: tuple[float, float, float]
    scan: str = ""  # its sensor_msgs/LaserScan topic, whose returns its safety filter avoids ("" none)
    cmd_vel_type: str = "Twist"

    def _absolute(self, name: str) -> str:
        return name if name.startswith("/") else f"/{self.namespace}/{name}"

    @property
    def odom_topic(self) -> str:
        return self._absolute(self.odom)

    @property
    def cmd_vel_topic(self) -> str:
        return self._absolute(self.cmd_vel)

    @property
    def scan_topic(self) -> str:
        return self._absolute(self.scan) if self.scan else ""


@dataclass(frozen=True)
class ExternalSpec:
    """The ``external:`` section: ``robots`` by id (every robot of the scenario), ``odom_wait``
    (wall s ``cmas run`` waits for every robot's odometry to flow) and ``odom_loss`` (wall s of
    silence of any robot's odometry that end the run failed)."""

    robots: dict[str, ExternalRobot]
    odom_wait: float = 30.0
    odom_loss: float = 2.0


#: A topic name relative to a namespace, or absolute: ROS name tokens separated by ``/``.
_TOPIC = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def default_external(scenario: Scenario, robot: str) -> ExternalRobot:
    specs: list[LeaderSpec | FollowerSpec] = [scenario.leader, *scenario.followers]
    pose = next(spec.pose for spec in specs if spec.id == robot)
    return ExternalRobot(robot, "odom", "cmd_vel", pose)


def with_external(scenario: Scenario, top: Fields) -> Scenario:
    """The scenario with its ``external:`` section: ``odom_wait``, ``odom_loss`` and, per robot id
    in ``robots``, ``namespace``, ``odom``, ``cmd_vel`` (ROS names), ``cmd_vel_type`` (``Twist`` or
    ``TwistStamped``) and ``odom_origin`` (``pose`` or [x, y, yaw]); two robots may not share a topic."""
    section = top.mapping("external", allowed=("robots", "odom_wait", "odom_loss"))
    given = section.mapping("robots", {})
    robots = {}
    for robot in given.data:
        if robot not in scenario.robot_ids:
            given.fail(robot, f"unknown robot (robots: {', '.join(scenario.robot_ids)})")
    for robot in scenario.robot_ids:
        entry = given.mapping(
            robot, {}, allowed=("namespace", "odom", "cmd_vel", "cmd_vel_type", "odom_origin", "scan")
        )
        default = default_external(scenario, robot)
        names = {}
        for key, value in (("namespace", default.namespace), ("odom", default.odom), ("cmd_vel", default.cmd_vel)) + (
            (("scan", ""),) if "scan" in entry else ()
        ):
            name = entry.text(key, value)
            if not _TOPIC.fullmatch(name) or (key == "namespace" and name.startswith("/")):
                what = "a namespace" if key == "namespace" else "a topic name (relative to the namespace, or absolute)"
                entry.fail(key, f"expected {what} of letters, digits and underscores, got {name!r}")
            names[key] = name
        origin = default.odom_origin
        if entry.get("odom_origin", "pose") != "pose":
            origin = entry.pose("odom_origin", reach=MAX_COORDINATE, turns=MAX_ANGLE)
        robots[robot] = ExternalRobot(
            names["namespace"],
            names["odom"],
            names["cmd_vel"],
            origin,
            names.get("scan", ""),
            entry.text("cmd_vel_type", "Twist", choices=CMD_VEL_TYPES),
        )
    for key in ("odom_topic", "cmd_vel_topic"):
        seen: dict[str, str] = {}
        for robot, external in robots.items():
            topic = getattr(external, key)
            if topic in seen:
                given.fail(robot, f"{topic} is also {seen[topic]}'s: every robot needs its own topics")
            seen[topic] = robot
    spec = ExternalSpec(
        robots,
        section.number("odom_wait", 30.0, positive=True, maximum=MAX_WAIT, unit="s"),
        section.number("odom_loss", 2.0, positive=True, maximum=MAX_WAIT, unit="s"),
    )
    if spec.odom_loss <= scenario.safety["odom_timeout"]:
        section.fail(
            "odom_loss",
            f"expected more than safety.odom_timeout ({scenario.safety['odom_timeout']:g} s: the agents stop "
            f"the robot first), got {spec.odom_loss:g}",
        )
    return replace(scenario, external=spec)


def with_faults(scenario: Scenario, top: Fields) -> Scenario:
    """The scenario with its ``faults:`` section: each entry a kill (``kill``, ``at``) or a silence
    (``silence: {from, to}``, ``start``, ``end``), checked against the robots, the graph's edges and
    the mission; every silence becomes a window of its edge's channel."""
    faults = []
    edges = scenario.graph_edges
    for entry in top.mappings("faults", []):
        if "kill" in entry:
            entry.expect_keys(("kill", "at"), required=("at",))
            robot = entry.text("kill")
            if robot not in scenario.robot_ids:
                entry.fail("kill", f"unknown robot {robot!r} (robots: {', '.join(scenario.robot_ids)})")
            at = entry.number("at", nonnegative=True, maximum=MAX_DURATION, unit="s")
            if not 0.0 < at < scenario.duration:
                entry.fail("at", f"expected a time inside the mission, 0 < at < {scenario.duration:g} s, got {at:g}")
            faults.append(Fault("kill", robot=robot, at=at))
        elif "silence" in entry:
            entry.expect_keys(("silence", "start", "end"), required=("start", "end"))
            edge = entry.mapping("silence", allowed=("from", "to"), required=("from", "to"))
            source, target = edge.text("from"), edge.text("to")
            for key, robot in (("from", source), ("to", target)):
                if robot not in scenario.robot_ids:
                    edge.fail(key, f"unknown robot {robot!r} (robots: {', '.join(scenario.robot_ids)})")
            if (source, target) not in edges:
                listed = ", ".join(f"{s} -> {t}" for s, t in edges)
                edge.fail("", f"{source} -> {target} is not an edge of the graph (edges: {listed})")
            start = entry.number("start", nonnegative=True, maximum=MAX_DURATION, unit="s")
            end = entry.number("end", nonnegative=True, maximum=MAX_DURATION, unit="s")
            if end <= start:
                entry.fail("end", f"expected end > start ({start:g} s), got {end:g}")
            if start >= scenario.duration:
                entry.fail("start", f"expected a time inside the mission (< {scenario.duration:g} s), got {start:g}")
            faults.append(Fault("silence", source=source, target=target, start=start, end=end))
        else:
            entry.fail(
                "", "expected a fault: {kill: <robot>, at: t} or {silence: {from: j, to: i}, start: t1, end: t2}"
            )
    silences = [f for f in faults if f.kind == "silence"]
    network = scenario.network
    if silences:
        network = network or NetworkSpec(graph_edges=tuple(edges))
        overrides = dict(network.overrides)
        for f in silences:
            channel = overrides.get((f.source, f.target), network.default)
            windows = tuple(sorted((*channel.silence, (f.start, f.end))))
            overrides[(f.source, f.target)] = replace(channel, silence=windows)
        network = replace(network, overrides=overrides)
    return replace(scenario, faults=tuple(faults), network=network)


def with_graph_schedule(scenario: Scenario, top: Fields) -> Scenario:
    """The scenario with its ``graph_schedule:`` section, checked over its mission (the followers'
    graph is the schedule's first, in force from t = 0, and checked with the others)."""
    try:
        initial = CommunicationGraph.from_config(scenario._graph_config(), require_leader_path=False)
    except ValueError as exc:
        raise ScenarioError(f"{scenario.path}: followers: {exc}") from None
    schedule = GraphSchedule.from_fields(
        top.mapping("graph_schedule"),
        initial,
        duration=scenario.duration,
        period=1.0 / scenario.control_rate,
        leader=scenario.leader.id,
    )
    return replace(scenario, graph_schedule=schedule)


def with_network(scenario: Scenario, top: Fields) -> Scenario:
    """The scenario with its ``network:`` section, checked against the graph and the timeout."""
    network = NetworkSpec.from_fields(top.mapping("network", {}), scenario.graph_edges)
    timeout, period = scenario.safety["neighbour_timeout"], 1.0 / scenario.control_rate
    for source, target in network.graph_edges:
        delay = network.channel(source, target).max_delay
        least = least_neighbour_timeout(delay, period)
        if timeout <= least:
            top.fail(
                "network",
                f"edge {source} -> {target} delays states up to {delay:g} s, and a follower holds a state up to "
                f"one control period ({period:g} s) longer: expected safety.neighbour_timeout above "
                f"{least:g} s, got {timeout:g} s (a follower stops on a state older than the timeout)",
            )
    return replace(scenario, network=network)
