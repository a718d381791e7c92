"""The ROS shell every robot agent shares (leader and followers).

An agent reads its own ``odom`` (nav_msgs/Odometry), decides a command at the control rate,
and publishes ``cmd_vel`` (geometry_msgs/Twist) and ``state`` (cmas_msgs/AgentState), all
relative to the robot's namespace. It is driven by odometry: each odometry sample at least one
control period after the previous decision triggers the next one, so a controller sees exactly the
pose its command answers. Faults are handled here, once, for every agent:

- non-finite odometry (NaN, inf) is refused, logged, and answered with a zero command;
- odometry older than ``odom_timeout`` seconds of wall time (a dead simulator or driver) makes
  the agent publish a zero command and report itself unhealthy: it never drives on stale data
  (``watchdog_stops``). With ``lockstep_source`` true (``cmas run``: the odometry comes from a
  lockstep simulator, which integrates nothing until each robot answered the step) a pause of the
  odometry is no danger, and a zero command would be taken for the step's answer: the watchdog
  then only logs and counts the stall (``odom_stalls``) and publishes nothing, neither cmd_vel
  nor state.

``odom_delay`` (s of simulated time, default 0) delays the agent's own odometry: it decides on the
newest pose stamped at least that long ago (:class:`cmas_common.delay_line.DelayLine`), the
impairment whose delay margin is finite (docs/robustness.md).

Statistics (``stats_file``, JSON): what it published, ``odom_received``, ``nan_odom``, and
``watchdog_stops`` / ``odom_stalls`` with the simulated stamps of the last odometry before each
(``watchdog_stop_stamps``, ``odom_stall_stamps``), so a stall at the end of the mission (the
simulator is done) can be told from one during it.
"""

from __future__ import annotations

import math
import time
from typing import Any, cast

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from cmas_common.actuators import ActuatorLimits
from cmas_common.angles import HeadingUnwrapper
from cmas_common.atomic import write_json_atomic
from cmas_common.conversions import stamp_seconds, time_msg, yaw_from_quaternion
from cmas_common.decisions import AgentDecision, decision_due
from cmas_common.delay_line import DelayLine
from cmas_common.publishers import CountingPublisher, publication_counts, wait_for_acknowledgements
from cmas_common.qos import DATA_QOS
from cmas_common.readiness import MatchGate
from cmas_common.runner import Managed
from cmas_msgs.msg import AgentState


class AgentNode(Managed, Node):
    """Base class: subclasses implement ``decide(t, pose) -> AgentDecision`` and may publish
    more topics (``after_publish``)."""

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        self.agent_id = self.get_namespace().strip("/") or node_name
        self.agent_index = self.param("agent_index", 0)
        self.control_rate = float(self.param("control_rate", 50.0))
        self.world_frame = self.param("world_frame", "world")
        self.odom_timeout = float(self.param("odom_timeout", 0.5))
        self.stats_file = self.param("stats_file", "")
        self.lockstep_source = bool(self.param("lockstep_source", False))
        self.limits = ActuatorLimits.from_parameters(self.param("v_max", 0.0), self.param("omega_max", 0.0))
        if self.control_rate <= 0:
            raise ValueError(f"control_rate: expected a positive rate in Hz, got {self.control_rate}")

        self.cmd_pub = CountingPublisher(self, Twist, "cmd_vel")
        self.state_pub = CountingPublisher(self, AgentState, "state")
        self.publishers_counted = [self.cmd_pub, self.state_pub]
        odom = self.create_subscription(Odometry, "odom", self._on_odom, DATA_QOS)
        # ~/ready: the readers a run expects for each topic (0: none awaited, as on a real robot)
        self.gate = MatchGate()
        self.gate.expect_readers(self.cmd_pub.publisher, int(self.param("cmd_vel_readers", 0)))
        self.gate.expect_readers(self.state_pub.publisher, int(self.param("state_readers", 0)))
        self.gate.expect_writers(odom)
        self.gate.serve(self)
        self.heading = HeadingUnwrapper()
        self.odom_delay = DelayLine(float(self.param("odom_delay", 0.0)))
        self.last_decision_time: float | None = None
        self.last_odom_wall = time.monotonic()
        self.last_odom_stamp = 0.0  # simulated time of the last odometry: the agent's "now"
        self.odom_received = 0
        self.stopped_reason = ""  # non-empty while the agent holds a zero command
        self.nan_odom = 0
        self.stalled = False  # no odometry for odom_timeout, noticed by the watchdog
        self.watchdog_stop_stamps: list[float] = []  # the zero commands the watchdog published
        self.odom_stall_stamps: list[float] = []  # the stalls it only logged (lockstep source)
        # The watchdog runs on the steady clock: under use_sim_time a dead simulator stops the
        # simulated clock, and a sim-time watchdog would never fire.
        self.create_timer(
            max(self.odom_timeout / 4.0, 0.02), self._watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def params_with_prefix(self, prefix: str) -> dict[str, Any]:
        """The values of the parameters ``<prefix>.<name>``, by name (e.g. ``reference.*``)."""
        return {name: cast(Parameter, p).value for name, p in self.get_parameters_by_prefix(prefix).items()}

    def param(self, name: str, default):
        """A parameter's value, declared with ``default`` unless already declared (from overrides)."""
        if self.has_parameter(name):
            return self.get_parameter(name).value
        return self.declare_parameter(name, default).value

    # -- subclass interface -------------------------------------------------------------------
    def decide(self, t: float, pose: tuple[float, float, float]) -> AgentDecision:
        """The decision at simulated time ``t`` for the robot at ``pose`` = (x, y, unwrapped heading)."""
        raise NotImplementedError

    # -- plumbing ------------------------------------------------------------------------------
    def _on_odom(self, msg: Odometry) -> None:
        self.odom_received += 1
        if self.stalled:
            self.get_logger().info(f"odometry again after {time.monotonic() - self.last_odom_wall:.2f} s")
            self.stalled = False
        self.last_odom_wall = time.monotonic()
        t = stamp_seconds(msg.header.stamp)
        self.last_odom_stamp = t
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        values = (t, p.x, p.y, q.x, q.y, q.z, q.w)
        if not all(math.isfinite(v) for v in values):
            self.nan_odom += 1
            self.get_logger().error(
                f"non-finite odometry at t={t:.3f} s ({self.nan_odom} so far): holding a zero command",
                throttle_duration_sec=1.0,
            )
            self._stop(t, "non-finite odometry")
            return
        pose = self.odom_delay.push(t, (p.x, p.y, self.heading(yaw_from_quaternion(q))))
        if not decision_due(t, self.last_decision_time, self.control_rate):
            return  # faster odometry than the control rate: decide at the control rate only
        self.last_decision_time = t
        decision = self.decide(t, pose)
        if not decision.ok:
            self._stop(t, decision.status, pose)
            return
        if self.stopped_reason:
            self.get_logger().info(f"driving again ({self.stopped_reason} cleared)")
            self.stopped_reason = ""
        v, omega = self.limits.saturate(decision.v, decision.omega)
        self._publish(t, pose, float(v), float(omega), decision.consensus_heading, decision.consensus_speed, True, "ok")

    def _stop(self, t: float, reason: str, pose=None) -> None:
        if reason != self.stopped_reason:
            self.get_logger().warn(f"stopping: {reason}")
            self.stopped_reason = reason
        pose = pose or (math.nan, math.nan, self.heading.value if self.heading.value is not None else math.nan)
        self._publish(t, pose, 0.0, 0.0, pose[2], 0.0, False, reason)

    def _watchdog(self) -> None:
        if self.stalled or not self.odom_received or time.monotonic() - self.last_odom_wall <= self.odom_timeout:
            return
        self.stalled = True
        if self.lockstep_source:  # the simulator waits for this agent's answer: nothing to stop
            self.odom_stall_stamps.append(self.last_odom_stamp)
            self.get_logger().warn(
                f"no odometry for {self.odom_timeout:g} s after t={self.last_odom_stamp:.2f} s: "
                "the lockstep simulator holds the robot; no command sent"
            )
            return
        if not self.stopped_reason:
            self.watchdog_stop_stamps.append(self.last_odom_stamp)
            self.get_logger().warn(f"no odometry for {self.odom_timeout:g} s: publishing a zero command")
            self._stop(self.last_odom_stamp, "stale odom")  # stamped at the last simulated time it saw

    def _publish(self, t, pose, v, omega, consensus_heading, consensus_speed, healthy, status) -> None:
        cmd = Twist()
        cmd.linear.x, cmd.angular.z = v, omega
        self.cmd_pub.publish(cmd)
        state = AgentState()
        state.header.stamp = time_msg(t)
        state.header.frame_id = self.world_frame
        state.agent_id, state.agent_index = self.agent_id, int(self.agent_index)
        state.x, state.y, state.heading = float(pose[0]), float(pose[1]), float(pose[2])
        state.speed, state.turn_rate = v, omega
        state.consensus_heading, state.consensus_speed = float(consensus_heading), float(consensus_speed)
        state.healthy, state.status = healthy, status
        self.state_pub.publish(state)
        self.after_publish(t)

    def after_publish(self, t: float) -> None:
        """Hook for subclasses that publish more per decision (the leader's tracking error)."""

    def extra_stats(self) -> dict[str, Any]:
        """Hook for subclasses: more statistics for the stats file (the follower's network edges)."""
        return {}

    def finish(self) -> None:
        """Called once at shutdown: let the last messages be acknowledged, write statistics."""
        if not wait_for_acknowledgements(self.publishers_counted):
            self.get_logger().warn("not every reader acknowledged the last messages")
        if self.stats_file:
            write_json_atomic(
                self.stats_file,
                {
                    "node": self.get_fully_qualified_name(),
                    "published": publication_counts(self.publishers_counted),
                    "odom_received": self.odom_received,
                    "nan_odom": self.nan_odom,
                    "lockstep_source": self.lockstep_source,
                    "watchdog_stops": len(self.watchdog_stop_stamps),
                    "watchdog_stop_stamps": self.watchdog_stop_stamps,
                    "odom_stalls": len(self.odom_stall_stamps),
                    "odom_stall_stamps": self.odom_stall_stamps,
                }
                | self.extra_stats(),
            )
