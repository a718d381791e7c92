"""Run-time faults are detected, logged and handled safely: nobody drives on stale or bad data.

The agents and the simulator, configured as ``cmas run`` configures them
(``cmas_tools.launch.parameters``), and how ``cmas run`` reads a node's exit status. How a node
process ends (``cmas_common.runner``) is tested in tests/common/test_runner.py."""

from __future__ import annotations

import math
import time

import pytest
from support import spin_until

pytestmark = pytest.mark.ros

CIRCLE = {"type": "circle", "center": [0.0, 0.0], "radius": 2.0, "speed": 0.2, "direction": 1, "start_phase": 0.0}


def odometry(t: float, x: float, y: float, yaw: float):
    from nav_msgs.msg import Odometry

    from cmas_common.conversions import set_quaternion_from_yaw, time_msg

    msg = Odometry()
    msg.header.stamp = time_msg(t)
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    set_quaternion_from_yaw(msg.pose.pose.orientation, yaw)
    return msg


def agent_state(t: float, heading: float, speed: float):
    from cmas_common.conversions import time_msg
    from cmas_msgs.msg import AgentState

    msg = AgentState()
    msg.header.stamp = time_msg(t)
    msg.consensus_heading, msg.consensus_speed, msg.healthy, msg.status = heading, speed, True, "ok"
    return msg


class Harness:
    """A probe node that feeds one agent and records its commands and states."""

    def __init__(self, executor, context, namespace: str):
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.node import Node

        from cmas_msgs.msg import AgentState

        self.executor = executor
        self.node = Node("probe", context=context)
        executor.add_node(self.node)
        self.odom = self.node.create_publisher(Odometry, f"{namespace}/odom", 10)
        self.cmds, self.states = [], []
        self.node.create_subscription(Twist, f"{namespace}/cmd_vel", self.cmds.append, 100)
        self.node.create_subscription(AgentState, f"{namespace}/state", self.states.append, 100)

    def wait_connected(self, *publishers):
        assert spin_until(
            self.executor, lambda: all(p.get_subscription_count() > 0 for p in (self.odom, *publishers)), 10
        )
        assert spin_until(
            self.executor, lambda: self.node.count_publishers(self.odom.topic_name.replace("odom", "state")) > 0, 10
        )

    def send(self, publisher, msg, expect_states: int):
        publisher.publish(msg)
        assert spin_until(self.executor, lambda: len(self.states) >= expect_states, 10), "the agent did not answer"


def leader_node(context, **params):
    from cmas_leader.leader_node import LeaderNode
    from cmas_tools.launch.parameters import as_parameter_overrides

    values = {"controller": "kanayama", "reference": CIRCLE, "odom_timeout": 0.3, **params}
    return LeaderNode(context=context, namespace="/leader", parameter_overrides=as_parameter_overrides(values))


def test_nan_odometry_is_refused_with_a_zero_command(executor, ros_context):
    leader = leader_node(ros_context)
    executor.add_node(leader)
    h = Harness(executor, ros_context, "/leader")
    h.wait_connected()
    h.send(h.odom, odometry(0.0, 2.0, 2.0, math.pi / 2), 1)
    assert h.states[-1].healthy and h.cmds[-1].linear.x != 0.0
    h.send(h.odom, odometry(0.02, math.nan, 2.0, math.pi / 2), 2)
    assert not h.states[-1].healthy and h.states[-1].status == "non-finite odometry"
    assert h.cmds[-1].linear.x == 0.0 and h.cmds[-1].angular.z == 0.0
    assert leader.nan_odom == 1
    h.send(h.odom, odometry(0.04, 2.0, 2.0, math.pi / 2), 3)
    assert h.states[-1].healthy, "fresh finite odometry resumes driving"


def test_stale_odometry_stops_the_robot(executor, ros_context):
    leader = leader_node(ros_context)
    executor.add_node(leader)
    h = Harness(executor, ros_context, "/leader")
    h.wait_connected()
    h.send(h.odom, odometry(1.5, 2.0, 2.0, math.pi / 2), 1)
    assert h.cmds[-1].linear.x != 0.0
    t0 = time.monotonic()
    assert spin_until(executor, lambda: len(h.states) >= 2, timeout=5), "the watchdog never fired"
    assert time.monotonic() - t0 >= 0.25
    assert h.states[-1].status == "stale odom" and not h.states[-1].healthy
    stamp = h.states[-1].header.stamp
    assert stamp.sec + 1e-9 * stamp.nanosec == 1.5, "stamped at the last simulated time seen, not the node clock"
    assert h.cmds[-1].linear.x == 0.0 and h.cmds[-1].angular.z == 0.0


def test_an_agent_sends_nothing_before_its_writers_have_their_readers(executor, ros_context):
    """With ``wait_for_readers`` (a restarted agent's), the ~/ready gate holds every decision, not
    only the clock's start: a successor gets odometry while the recorder is still discovering its
    new writers (what it sent then would be lost). Two readers of cmd_vel expected, the probe is
    one: no command until a second reader."""
    from geometry_msgs.msg import Twist

    leader = leader_node(ros_context, cmd_vel_readers=2, wait_for_readers=True)
    executor.add_node(leader)
    h = Harness(executor, ros_context, "/leader")
    h.wait_connected()
    for k in range(5):
        h.odom.publish(odometry(0.02 * k, 2.0, 2.0, math.pi / 2))
    assert spin_until(executor, lambda: leader.odom_received >= 5, 10)
    assert not h.cmds and not h.states, "decided before its cmd_vel had the readers it expects"
    second: list = []
    h.node.create_subscription(Twist, "/leader/cmd_vel", second.append, 100)
    assert spin_until(executor, lambda: leader.cmd_pub.publisher.get_subscription_count() >= 2, 10)
    h.send(h.odom, odometry(0.1, 2.0, 2.0, math.pi / 2), 1)
    assert h.cmds[-1].linear.x != 0.0 and spin_until(executor, lambda: bool(second), 10)


def test_follower_stops_when_a_neighbour_goes_silent(executor, ros_context):
    from cmas_follower.follower_node import FollowerNode
    from cmas_msgs.msg import AgentState
    from cmas_tools.launch.parameters import as_parameter_overrides

    follower = FollowerNode(
        context=ros_context,
        namespace="/follower_3",
        parameter_overrides=as_parameter_overrides(
            {
                "agent_index": 3,
                "neighbours": ["follower_1"],
                "neighbour_weights": [1.0],
                "leader_weight": 0.0,
                "neighbour_timeout": 0.1,
                "odom_timeout": 5.0,
            }
        ),
    )
    executor.add_node(follower)
    h = Harness(executor, ros_context, "/follower_3")
    neighbour = h.node.create_publisher(AgentState, "/follower_1/state", 10)
    h.wait_connected(neighbour)
    h.send(h.odom, odometry(0.0, 0.0, 0.0, 0.0), 1)
    assert h.states[-1].status == "waiting for follower_1" and h.cmds[-1].linear.x == 0.0
    neighbour.publish(agent_state(0.0, 0.5, 0.2))
    spin_until(executor, lambda: "follower_1" in follower.heard, 5)
    h.send(h.odom, odometry(0.02, 0.0, 0.0, 0.0), 2)
    assert h.states[-1].healthy and h.cmds[-1].angular.z == pytest.approx(0.5)
    h.send(h.odom, odometry(0.2, 0.0, 0.0, 0.0), 3)  # the neighbour's last state is now 0.2 s old
    assert not h.states[-1].healthy and h.states[-1].status.startswith("stale neighbour follower_1")
    assert h.cmds[-1].linear.x == 0.0 and h.cmds[-1].angular.z == 0.0


class LogLines:
    """A stand-in for a node's logger that keeps what it was told, by level."""

    def __init__(self):
        self.lines: list[tuple[str, str]] = []

    def __getattr__(self, level):
        return lambda text, **kwargs: self.lines.append((level, text))


def test_the_start_wait_is_not_logged_but_a_long_one_is(executor, ros_context):
    """Every follower waits for its sources' first state at t = 0 (the team offline's first step
    too): 2N log lines at the clock's start were a stall. A wait past START_WAIT_QUIET_S, or any
    other stop, is logged once; "driving again" only after a logged stop."""
    from cmas_common.agent_node import START_WAIT_QUIET_S
    from cmas_follower.follower_node import FollowerNode
    from cmas_msgs.msg import AgentState
    from cmas_tools.launch.parameters import as_parameter_overrides

    follower = FollowerNode(
        context=ros_context,
        namespace="/follower_3",
        parameter_overrides=as_parameter_overrides(
            {"agent_index": 3, "neighbours": ["follower_1"], "neighbour_weights": [1.0], "leader_weight": 0.0}
        ),
    )
    log = LogLines()
    follower.get_logger = lambda: log
    executor.add_node(follower)
    h = Harness(executor, ros_context, "/follower_3")
    neighbour = h.node.create_publisher(AgentState, "/follower_1/state", 10)
    h.wait_connected(neighbour)
    h.send(h.odom, odometry(0.0, 0.0, 0.0, 0.0), 1)
    h.send(h.odom, odometry(0.02, 0.0, 0.0, 0.0), 2)
    assert h.states[-1].status == "waiting for follower_1" and not log.lines
    late = START_WAIT_QUIET_S + 0.1
    h.send(h.odom, odometry(late, 0.0, 0.0, 0.0), 3)
    h.send(h.odom, odometry(late + 0.02, 0.0, 0.0, 0.0), 4)
    assert log.lines == [("warn", "stopping: waiting for follower_1")]
    neighbour.publish(agent_state(late, 0.5, 0.2))
    spin_until(executor, lambda: "follower_1" in follower.heard, 5)
    h.send(h.odom, odometry(late + 0.04, 0.0, 0.0, 0.0), 5)
    assert h.states[-1].healthy and log.lines[-1] == ("info", "driving again (waiting for follower_1 cleared)")


def test_simulator_stops_a_robot_without_fresh_commands(executor, ros_context):
    from geometry_msgs.msg import Twist

    from cmas_sim.sim_node import SimulatorNode
    from cmas_tools.launch.parameters import as_parameter_overrides

    sim = SimulatorNode(
        context=ros_context,
        parameter_overrides=as_parameter_overrides(
            {
                "robots": ["r1"],
                "initial_poses": [0.0, 0.0, 0.0],
                "duration": 0.4,
                "speed": 0.0,
                "lockstep": True,
                "command_wait": 0.2,
                "cmd_timeout": 0.1,
            }
        ),
    )
    executor.add_node(sim)
    from rclpy.node import Node

    probe = Node("probe", context=ros_context)
    executor.add_node(probe)
    cmd = probe.create_publisher(Twist, "/r1/cmd_vel", 10)
    assert spin_until(executor, lambda: cmd.get_subscription_count() > 0, 10)
    sim.start()
    go = Twist()
    go.linear.x = 1.0
    cmd.publish(go)  # one command at t = 0, then silence
    assert spin_until(executor, lambda: sim.done, timeout=30)
    # driven for cmd_timeout (0.1 s) at 1 m/s, then stopped: x stays near 0.1 m, not 0.4 m
    assert 0.09 <= sim.poses[0, 0] <= 0.13, sim.poses
    assert sum(sim.commands_missing) > 0, "the missing answers were counted"


def test_simulator_refuses_to_start_before_its_topics_are_matched(executor, ros_context):
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger
    from tf2_msgs.msg import TFMessage

    from cmas_sim.sim_node import SimulatorNode
    from cmas_tools.launch.parameters import as_parameter_overrides

    sim = SimulatorNode(
        context=ros_context,
        parameter_overrides=as_parameter_overrides(
            {"robots": ["r1"], "initial_poses": [0.0, 0.0, 0.0], "duration": 0.1, "speed": 0.0}
        ),
    )
    probe = Node("probe", context=ros_context)
    for node in (sim, probe):
        executor.add_node(node)
    client = probe.create_client(Trigger, "/simulator/start")
    assert spin_until(executor, client.service_is_ready, 10)

    def ask():
        future = client.call_async(Trigger.Request())
        assert spin_until(executor, future.done, 10)
        return future.result()

    refused = ask()
    assert not refused.success and "/r1/odom" in refused.message and "/r1/cmd_vel" in refused.message
    assert "/clock" in refused.message, "the recorder must hear the clock from its first tick"
    assert not sim.started
    probe.create_subscription(Odometry, "/r1/odom", lambda m: None, 10)
    probe.create_publisher(Twist, "/r1/cmd_vel", 10)
    assert spin_until(executor, lambda: sim.not_ready() == ["/tf (no reader)", "/clock (no reader)"], 10)
    probe.create_subscription(Clock, "/clock", lambda m: None, 10)
    probe.create_subscription(TFMessage, "/tf", lambda m: None, 10)  # /tf_static is transient local: not awaited
    assert spin_until(executor, lambda: not sim.not_ready(), 10)
    assert ask().success and sim.started


def test_cmas_run_reads_a_timed_out_teardown_as_a_warning(tmp_path):
    """A node that flushed its data and then hung in its teardown ends with TEARDOWN_TIMED_OUT
    (tests/common/test_runner.py): cmas run tells that exit from a failure (a warning, the run's
    data is complete)."""
    import subprocess

    from cmas_common.runner import TEARDOWN_TIMED_OUT
    from cmas_tools.launch.processes import Child, teardown_timed_out

    as_child = lambda rc: Child("node", subprocess.CompletedProcess([], rc), tmp_path / "log")  # noqa: E731
    assert teardown_timed_out(as_child(TEARDOWN_TIMED_OUT))
    assert not teardown_timed_out(as_child(1)) and not teardown_timed_out(as_child(0))
