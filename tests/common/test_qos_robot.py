"""An agent beside a robot outside cmas (``external_robot``): its odom and cmd_vel QoS match the
endpoints a driver, Nav2 or ros_gz_bridge create with the usual defaults, its frames and mission
time, and the zero commands it leaves the robot with (cmas_common.agent_node, cmas_common.qos)."""

from __future__ import annotations

import math

import pytest

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from std_msgs.msg import Empty  # noqa: E402
from support import spin_until  # noqa: E402

from cmas_common.agent_node import AgentNode  # noqa: E402
from cmas_common.conversions import pose_in_world, seconds_since, set_quaternion_from_yaw, time_msg  # noqa: E402
from cmas_common.decisions import AgentDecision  # noqa: E402
from cmas_common.qos import ROBOT_COMMAND_QOS, ROBOT_ODOM_QOS  # noqa: E402


class Probe(AgentNode):
    """An agent that drives at (0.3, 0.1) and remembers what it was asked to decide on."""

    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        self.seen: list[tuple[float, tuple[float, float, float]]] = []

    def decide(self, t, pose):
        self.seen.append((t, pose))
        return AgentDecision(0.3, 0.1, pose[2], 0.3)


def external_probe(context, origin=(1.0, 2.0, math.pi / 2), start=-1.0, stop_after=0.0, **extra):
    overrides = {
        "external_robot": True,
        "odom_origin": list(origin),
        "mission_start": start,
        "stop_after": stop_after,
        "odom_topic": "/tb3_0/odom",
        "cmd_vel_topic": "/tb3_0/cmd_vel",
        "v_max": 0.22,
        **extra,
    }
    return Probe(
        namespace="robot", context=context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]
    )


def odometry(stamp_s: float, x: float, y: float, yaw: float) -> Odometry:
    msg = Odometry()
    msg.header.stamp = time_msg(stamp_s)
    msg.header.frame_id, msg.child_frame_id = "tb3_0/odom", "tb3_0/base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    set_quaternion_from_yaw(msg.pose.pose.orientation, yaw)
    return msg


def robot_driver(context, executor, agent, command_type=Twist, odom_qos=10, *others):
    """The robot's side of ``agent``: a node publishing its odometry on /tb3_0/odom (``odom_qos``)
    and keeping the commands it hears on /tb3_0/cmd_vel (``command_type``), both matched (and
    each (type, topic) of ``others``, a publisher on that node, matched too) before it returns
    (the odometry publisher, the commands, the publishers of ``others``)."""
    driver = rclpy.create_node("driver", context=context)
    executor.add_node(agent)
    executor.add_node(driver)
    odom = driver.create_publisher(Odometry, "/tb3_0/odom", odom_qos)
    commands: list = []
    driver.create_subscription(command_type, "/tb3_0/cmd_vel", commands.append, 10)
    extra = [driver.create_publisher(kind, topic, 10) for kind, topic in others]
    assert spin_until(
        executor,
        lambda: (
            all(p.get_subscription_count() >= 1 for p in (odom, *extra))
            and agent.cmd_pub.publisher.get_subscription_count() >= 1
        ),
    )
    return odom, commands, extra


def test_the_profiles_say_what_they_are():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    assert ROBOT_ODOM_QOS.reliability == ReliabilityPolicy.BEST_EFFORT
    assert ROBOT_COMMAND_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert ROBOT_COMMAND_QOS.durability == DurabilityPolicy.VOLATILE and ROBOT_COMMAND_QOS.depth == 10


def test_pose_in_world_and_mission_time():
    x, y, yaw = pose_in_world((1.0, 2.0, math.pi / 2), 1.0, 0.0, 0.0)  # 1 m ahead, facing world +y
    assert (x, y, yaw) == pytest.approx((1.0, 3.0, math.pi / 2))
    stamp = Time(sec=1_797_000_000, nanosec=250_000_000)
    assert seconds_since(stamp, 1_797_000_000 * 10**9) == pytest.approx(0.25, abs=1e-9)
    assert seconds_since(stamp, 0) == stamp.sec + 1e-9 * stamp.nanosec  # the sim's rule, bit for bit


@pytest.mark.parametrize("driver_qos", [10, qos_profile_sensor_data], ids=["default-reliable", "sensor-data"])
def test_a_driver_with_the_usual_qos_is_heard_and_hears_the_agent(ros_context, executor, driver_qos):
    """The robot side as a driver writes it: ``create_publisher(Odometry, "odom", 10)`` (or the
    sensor-data profile) and ``create_subscription(Twist, "cmd_vel", cb, 10)``."""
    agent = external_probe(ros_context, start=0.0)
    odom, commands, _ = robot_driver(ros_context, executor, agent, Twist, driver_qos)
    k = [0]

    def publish_and_check() -> bool:
        k[0] += 1
        odom.publish(odometry(0.03 * k[0], 0.0, 0.0, 0.0))
        return len(commands) >= 3

    assert spin_until(executor, publish_and_check, timeout=10.0, step=0.03), "the driver heard no command"
    assert commands[-1].linear.x == pytest.approx(0.22) and commands[-1].angular.z == pytest.approx(0.1)
    t, pose = agent.seen[0]
    assert pose == pytest.approx((1.0, 2.0, math.pi / 2))  # the odometry's origin is the robot's pose in the world


def test_nothing_before_the_start_then_mission_time_then_zero_at_the_end(ros_context, executor):
    agent = external_probe(ros_context, start=-1.0, stop_after=0.2)
    odom, commands, _ = robot_driver(ros_context, executor, agent)
    base = 1_797_000_000.0  # wall-clock stamps
    for k in range(5):
        odom.publish(odometry(base + 0.02 * k, 0.0, 0.0, 0.0))
        executor.spin_once(timeout_sec=0.02)
    spin_until(executor, lambda: False, timeout=0.3)
    assert agent.seen == [] and commands == [], "no decision before mission_start is set"
    results = agent.set_parameters([Parameter("mission_start", value=base + 0.1)])
    assert results[0].successful
    for k in range(5, 30):  # 0.1 s before the start to 0.48 s after it
        odom.publish(odometry(base + 0.02 * k, 0.01 * k, 0.0, 0.0))
        executor.spin_once(timeout_sec=0.02)
    spin_until(executor, lambda: commands and commands[-1].linear.x == 0.0, timeout=3.0)
    times = [t for t, _ in agent.seen]
    assert times[0] >= 0.0 and times[0] == pytest.approx(0.0, abs=0.021) and times[-1] < 0.2
    assert commands[-1].linear.x == 0.0 and commands[-1].angular.z == 0.0, "stop_after: a zero command"
    assert agent.mission_over and agent.final_zero_commands == 1
    moved = agent.set_parameters([Parameter("mission_start", value=base + 5.0)])
    assert not moved[0].successful, "the start cannot move once the mission ran"


def test_finishing_leaves_the_robot_with_a_zero_command(ros_context, executor):
    agent = external_probe(ros_context, start=0.0)
    odom, commands, _ = robot_driver(ros_context, executor, agent)
    odom.publish(odometry(1.0, 0.0, 0.0, 0.0))
    assert spin_until(executor, lambda: len(commands) >= 1)
    assert commands[-1].linear.x > 0
    agent.finish()
    assert spin_until(executor, lambda: len(commands) >= 2)
    assert (commands[-1].linear.x, commands[-1].angular.z) == (0.0, 0.0)


def test_a_bad_origin_is_refused(ros_context):
    with pytest.raises(ValueError, match="odom_origin"):
        external_probe(ros_context, origin=(0.0, math.nan, 0.0))


def test_a_bad_command_type_is_refused(ros_context):
    with pytest.raises(ValueError, match="cmd_vel_type: expected one of Twist, TwistStamped, got 'Twist2'"):
        external_probe(ros_context, cmd_vel_type="Twist2")


def test_a_twist_stamped_answers_its_odometry_in_the_base_frame_and_a_stop_is_stamped_now(ros_context, executor):
    """A driver that takes TwistStamped (Jazzy's diff_drive_controller): a decision is stamped
    with the odometry it answers, in the odometry's child frame; the zero command of the end is
    stamped now (that driver drops a command whose stamp is older than its timeout)."""
    agent = external_probe(ros_context, start=0.0, cmd_vel_type="TwistStamped")
    odom, commands, _ = robot_driver(ros_context, executor, agent, TwistStamped)
    odom.publish(odometry(1.25, 0.0, 0.0, 0.0))
    assert spin_until(executor, lambda: len(commands) >= 1)
    decided = commands[-1]
    assert (decided.header.stamp.sec, decided.header.stamp.nanosec) == (1, 250_000_000)
    assert decided.header.frame_id == "tb3_0/base_link" and decided.twist.linear.x == pytest.approx(0.22)
    agent.finish()
    assert spin_until(executor, lambda: len(commands) >= 2)
    zero = commands[-1]
    assert (zero.twist.linear.x, zero.twist.angular.z) == (0.0, 0.0) and zero.header.frame_id == "tb3_0/base_link"
    assert zero.header.stamp.sec > 1_000_000_000, "stamped with the wall clock, not the last odometry's stamp"


def test_the_team_stop_leaves_the_robot_with_a_zero_command_and_nothing_more_is_decided(ros_context, executor):
    """One std_msgs/Empty on /cmas/stop, as ``ros2 topic pub`` sends it (default QoS): a zero
    command at once, the stop sent on once from the agent's own writer (for the nodes that had
    not matched the sender yet), then no decision on the odometry that keeps coming."""
    agent = external_probe(ros_context, start=0.0)
    listener = rclpy.create_node("listener", context=ros_context)
    executor.add_node(listener)
    heard: list = []
    listener.create_subscription(Empty, "/cmas/stop", heard.append, 10)
    odom, commands, (stop,) = robot_driver(ros_context, executor, agent, Twist, 10, (Empty, "/cmas/stop"))
    assert spin_until(executor, lambda: agent.team_stop_relay.get_subscription_count() >= 2)  # the listener's too
    odom.publish(odometry(1.0, 0.0, 0.0, 0.0))
    assert spin_until(executor, lambda: len(commands) >= 1) and commands[-1].linear.x > 0
    stop.publish(Empty())
    assert spin_until(executor, lambda: agent.team_stop_at is not None and len(commands) >= 2 and len(heard) >= 2)
    assert (commands[-1].linear.x, commands[-1].angular.z) == (0.0, 0.0) and agent.team_stop_at == 1.0
    stop.publish(Empty())  # a second stop: heard, not sent on again
    assert spin_until(executor, lambda: len(heard) >= 3)
    spin_until(executor, lambda: False, timeout=0.3)
    assert len(heard) == 3, "the driver's two stops and the agent's one"
    decided = len(agent.seen)
    for k in range(1, 6):  # odometry goes on: no decision, no command
        odom.publish(odometry(1.0 + 0.03 * k, 0.0, 0.0, 0.0))
        executor.spin_once(timeout_sec=0.03)
    spin_until(executor, lambda: False, timeout=0.3)
    assert len(agent.seen) == decided and len(commands) == 2
    agent.finish()  # its last command was zero: none more
    spin_until(executor, lambda: False, timeout=0.2)
    assert len(commands) == 2
