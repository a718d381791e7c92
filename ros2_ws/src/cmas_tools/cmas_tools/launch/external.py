"""``cmas run --external-robots``: the leader, the followers and the recorder beside robots that
are outside cmas (Gazebo, real robots), on wall-clock time.

There is no simulator and no ``/clock``: each robot's driver publishes its odometry (wall-clock
stamps, its own odometry frame) and listens on its ``cmd_vel``. ``cmas run`` keeps a
:class:`RobotLink` of its own to every robot: it hears each robot's odometry (the run starts only
once every robot's flows, and a robot whose odometry falls silent for ``external.odom_loss`` s
ends the run failed) and holds a publisher on each robot's ``cmd_vel`` for the zero command it
sends last, whatever ended the run; once every robot's odometry flows it publishes on
``/tf_static`` each robot's ``world_frame -> odom frame`` at its ``odom_origin``
(:meth:`RobotLink.publish_odometry_origins`; the drivers publish ``odom -> base`` themselves).
The mission starts when :func:`start_mission` sets every agent's ``mission_start`` parameter
(ROS time of t = 0, a moment ahead, the same for all, through each node's standard
``set_parameters`` service), and ends ``duration`` s later (:func:`supervise_external`), or at
the team-wide stop (``/cmas/stop``); each agent sends a zero command itself at ``stop_after``, at
the stop and when it finishes (:class:`cmas_common.agent_node.AgentNode`). Stop order (:func:`stop_external`): the
agents (their zero commands go to the robots and the bag), a zero command from the link to every
robot whose agent did not end cleanly, the recorder (it drains), then a zero command from the link
to every robot. docs/real-robots.md tells the whole story.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field

from nav_msgs.msg import Odometry
from rcl_interfaces.srv import SetParameters
from rclpy.duration import Duration
from rclpy.parameter import Parameter

from cmas_common.command_types import command_class, command_message
from cmas_common.qos import ROBOT_COMMAND_QOS, ROBOT_ODOM_QOS
from cmas_sim.frames import odom_frame, odometry_origins, static_transforms_publisher
from cmas_tools.launch.parameters import command_topic, odometry_topic
from cmas_tools.launch.processes import (
    COMPLETE,
    Child,
    CpuMeter,
    Ending,
    Outcome,
    RunError,
    check_alive,
    death_notice,
    stop,
    teardown_timed_out,
)
from cmas_tools.launch.supervision import PublisherWatch, TeamStopWatch, ask_ready, unmatched
from cmas_tools.scenario import Scenario
from cmas_tools.signals import spin_once, spin_until_future_complete

#: How far ahead of the moment it is set the mission's t = 0 lies (s): every agent has its
#: ``mission_start`` before any odometry stamped after it arrives.
START_LEAD_S = 1.0
#: After the mission's end, how long the runner keeps running so that each agent's own end of
#: mission (one zero command at ``stop_after``) goes out first (s).
END_SETTLE_S = 0.5


@dataclass
class _Heard:
    count: int = 0
    last: float = field(default_factory=time.monotonic)  # wall (monotonic) time of the last message
    base_frame: str = ""  # the odometry's child_frame_id: the frame of a TwistStamped to the robot
    odom_frame: str = ""  # the odometry's frame_id: the frame whose origin is the robot's odom_origin


class RobotLink:
    """``cmas run``'s own link to the robots: each robot's odometry heard (best effort, as the
    agents hear it), a publisher on each robot's ``cmd_vel`` (of its ``cmd_vel_type``) for the
    final zero command, and one on ``/tf_static`` for the robots' odometry frames."""

    def __init__(self, node, scenario: Scenario):
        self.node = node
        self.scenario = scenario
        self.frames_pub = static_transforms_publisher(node)
        self.heard: dict[str, _Heard] = {}
        self.stoppers = {}
        self.command_types = {robot: scenario.external_robot(robot).cmd_vel_type for robot in scenario.robot_ids}
        for robot, kind in self.command_types.items():
            self.heard[robot] = _Heard()

            def on_odom(msg, robot=robot) -> None:
                heard = self.heard[robot]
                heard.count += 1
                heard.last = time.monotonic()
                heard.base_frame, heard.odom_frame = msg.child_frame_id, msg.header.frame_id

            node.create_subscription(Odometry, odometry_topic(scenario, robot, True), on_odom, ROBOT_ODOM_QOS)
            topic = command_topic(scenario, robot, True)
            self.stoppers[robot] = node.create_publisher(command_class(kind), topic, ROBOT_COMMAND_QOS)
        self.topics = {robot: odometry_topic(scenario, robot, True) for robot in scenario.robot_ids}

    def publish_odometry_origins(self) -> None:
        """``world_frame -> odom frame`` of every robot on /tf_static (transient local: a late tf2
        listener gets it too), at its ``odom_origin``; the odom frame is the one its odometry is
        stamped in (``<namespace>/odom`` while none was heard)."""
        robots = self.scenario.robot_ids
        specs = [self.scenario.external_robot(robot) for robot in robots]
        frames = [self.heard[robot].odom_frame or odom_frame(spec.namespace) for robot, spec in zip(robots, specs)]
        world = self.scenario.world_frame
        self.frames_pub.publish(odometry_origins(time.time(), world, frames, [spec.odom_origin for spec in specs]))

    def not_flowing(self, window: float) -> list[str]:
        """The robots whose odometry is not flowing: fewer than two messages yet, or none for ``window`` s."""
        now = time.monotonic()
        return [r for r, h in self.heard.items() if h.count < 2 or now - h.last > window]

    def silent(self, seconds: float) -> str | None:
        """The first robot whose odometry has been silent for more than ``seconds``, as a phrase."""
        now = time.monotonic()
        for robot, heard in self.heard.items():
            if now - heard.last > seconds:
                return f"{self.topics[robot]} silent for {now - heard.last:.1f} s (after {heard.count} messages)"
        return None

    def stop_robots(self, robots=None, wait: float = 2.0) -> list[str]:
        """A zero command to each of ``robots`` (default all), then wait up to ``wait`` s for the
        robots to acknowledge it; the robots it was sent to."""
        robots = list(self.stoppers) if robots is None else list(robots)
        for robot in robots:
            stamp = self.node.get_clock().now().to_msg()  # now: a driver drops a TwistStamped older than its timeout
            zero = command_message(self.command_types[robot], 0.0, 0.0, stamp, self.heard[robot].base_frame)
            self.stoppers[robot].publish(zero)
        deadline = time.monotonic() + wait
        for robot in robots:
            self.stoppers[robot].wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        return robots


def wait_for_robots(
    node, executor, graph: dict[str, tuple[int, int]], children: list[Child], link: RobotLink, timeout: float,
    ready_clients, odom_window: float,
) -> None:  # fmt: skip
    """Spin until every topic of ``graph`` has its publishers and subscribers, every robot's
    odometry flows (:meth:`RobotLink.not_flowing` within ``odom_window`` s) and every node of
    ``ready_clients`` says its writers and readers are matched (``~/ready``); a :class:`RunError`
    naming what is missing after ``timeout`` s, or a process that died."""
    deadline = time.monotonic() + timeout
    waiting = dict(ready_clients)
    while True:
        check_alive(children)
        missing = unmatched(node, graph)
        silent = [f"{link.topics[r]} not flowing" for r in link.not_flowing(odom_window)]
        answers = {}
        if not missing and not silent:
            answers = ask_ready(executor, waiting, answer_wait=5.0)
            if not waiting:
                return
        if time.monotonic() > deadline:
            said = missing + silent + [f"{name}: {answer}" for name, answer in answers.items()]
            raise RunError(
                f"the robots' team is not ready after {timeout:g} s (is every robot's driver or the external "
                f"simulator running, on this domain?): " + "; ".join(said or [f"{name}: not ready" for name in waiting])
            )
        spin_once(executor, 0.1)


def start_mission(node, executor, agents: list[str], lead: float = START_LEAD_S) -> float:
    """Set ``mission_start`` (ROS time, s, ``lead`` s from now) on every agent node of ``agents``
    (fully qualified names) through its ``set_parameters`` service; return it. An agent that does
    not accept it is a :class:`RunError`."""
    start = time.time() + lead
    request = SetParameters.Request()
    request.parameters = [Parameter("mission_start", Parameter.Type.DOUBLE, start).to_parameter_msg()]
    futures = {}
    for agent in agents:
        client = node.create_client(SetParameters, f"{agent}/set_parameters")
        if not client.wait_for_service(timeout_sec=5.0):
            raise RunError(f"{agent}: no set_parameters service: cannot start its mission")
        futures[agent] = client.call_async(request)
    for agent, future in futures.items():
        spin_until_future_complete(executor, future, 5.0)
        result = future.result() if future.done() else None
        if result is None or not result.results[0].successful:
            reason = result.results[0].reason if result is not None else "no answer"
            raise RunError(f"{agent}: refused mission_start: {reason}")
    return start


def supervise_external(
    executor, children: list[Child], link: RobotLink, end: float, odom_loss: float, watch: PublisherWatch | None,
    team_stop: TeamStopWatch | None = None,
) -> Outcome:  # fmt: skip
    """Spin until the wall clock (``time.time()``) reaches ``end``; return the :class:`Outcome`:
    complete, died (a process of the run died), failed (a robot's odometry stopped for
    ``odom_loss`` s: its driver or the external simulator is gone), contaminated or stopped (the
    team-wide stop, heard by ``team_stop``)."""
    started = time.monotonic()
    while time.time() < end:
        spin_once(executor, 0.1)
        intruder = watch.foreign() if watch is not None else None
        if intruder is not None:
            return Outcome(Ending.CONTAMINATED, intruder)
        stopped = team_stop.outcome() if team_stop is not None else None
        if stopped is not None:
            return stopped
        silent = link.silent(odom_loss)
        if silent is not None:
            return Outcome(
                Ending.FAILED,
                f"the robots' odometry stopped: {silent} (the robot's driver or the external simulator is gone)",
            )
        for child in children:
            if child.process.poll() is not None:
                return Outcome(
                    Ending.DIED, death_notice(child, f"{time.monotonic() - started:.1f} s after the start"), child.name
                )
    return COMPLETE


def stop_external(children: list[Child], recorder: Child | None, link: RobotLink | None) -> None:
    """The stop of an external-robots run: the agents (and the viz node) first, each sending its
    robot a zero command as it finishes; the link's zero command to the robots whose agent did
    not end cleanly (killed, crashed; not one whose teardown hung after its data was flushed, its
    zero command sent and counted: the bag would hold a command no node counted); the recorder
    (it drains); the link's zero command to every robot last."""
    others = [c for c in children if c is not recorder]
    stop(others, grace=max((c.stop_grace() for c in others), default=0.0))
    if link is not None:
        unclean = [
            node.split("/")[1]
            for c in others
            if c.process.returncode not in (0, -signal.SIGINT) and not teardown_timed_out(c)
            for node in c.nodes
            if node.endswith("/controller")
        ]
        if unclean:
            link.stop_robots(unclean)
    if recorder is not None:
        stop([recorder], grace=recorder.stop_grace())
    if link is not None:
        link.stop_robots()


def mission_record(scenario: Scenario, outcome: Outcome, start: float | None, end_wall: float, duration: float) -> dict:
    """The run's record beside external robots (``<bag>/run/run.json``, which the run's status
    reads: :func:`cmas_tools.analysis.run_status.read_run_record`): its kind, the mission's start
    (ROS time, s; None if it never started), the mission time reached (wall s since then), whether
    the whole duration ran, the robots."""
    reached = max(0.0, min(end_wall - start, duration)) if start is not None else 0.0
    return {
        "kind": "external",
        "mission_start": start,
        "mission_time": reached,
        "completed": outcome.complete and start is not None,
        "robots": list(scenario.robot_ids),
    }


def run_mission(
    node, executor, scenario: Scenario, graph, children: list[Child], link: RobotLink, ready_clients,
    duration: float, timeout: float, mission: dict, team_stop: TeamStopWatch | None = None,
) -> tuple[Outcome, float | None]:  # fmt: skip
    """The mission beside external robots, once the processes are started: wait for the team and
    the robots (:func:`wait_for_robots`), start it (:func:`start_mission`), supervise it
    (:func:`supervise_external`) for ``duration`` s plus :data:`END_SETTLE_S`; fill ``mission``
    (wall time and CPU at the start and the end, as ``cmas run`` keeps them). Returns the outcome
    and the mission's start (ROS time, s; None if it did not start). A :class:`RunError` if the
    team never became ready."""
    spec = scenario.external
    odom_wait = spec.odom_wait if spec is not None else timeout
    odom_loss = spec.odom_loss if spec is not None else 2.0
    wall_start = time.monotonic()
    wait_for_robots(
        node, executor, graph, children, link, max(timeout, odom_wait), ready_clients, scenario.safety["odom_timeout"]
    )
    watch = PublisherWatch(node, graph)  # this run's publishers (and the robots' drivers); any other contaminates it
    link.publish_odometry_origins()
    agents = [f"/{robot}/controller" for robot in scenario.robot_ids]
    start = start_mission(node, executor, agents)
    print(
        f"run: started beside external robots: every robot's odometry flows, every node discovered its peers in "
        f"{time.monotonic() - wall_start:.1f} s; the mission starts at {start:.3f} s (ROS time) for {duration:g} s "
        f"of wall-clock time",
        flush=True,
    )
    meter = CpuMeter(children)
    mission["start"] = (time.monotonic(), meter.read(), meter.by_child())
    outcome = supervise_external(executor, children, link, start + duration + END_SETTLE_S, odom_loss, watch, team_stop)
    mission["end"] = (time.monotonic(), meter.read(), meter.by_child())
    return outcome, start
