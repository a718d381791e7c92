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

**The team-wide stop** (:mod:`cmas_common.team_stop`): a message on ``/cmas/stop``, from anyone,
makes the agent send one zero command at once (in lockstep, where the simulator takes one command
a step, a zero answer to each odometry from then on) and decide nothing more, whatever its robot and
its mission (``team_stop`` in its statistics: the mission time of its last odometry then), and
send the stop on once from its own writer, for the nodes that had not yet matched the sender's
(:mod:`cmas_common.team_stop`). A stop after the mission's end changes nothing.

Statistics (``stats_file``, JSON): what it published, ``odom_received``, ``nan_odom``, and
``watchdog_stops`` / ``odom_stalls`` with the simulated stamps of the last odometry before each
(``watchdog_stop_stamps``, ``odom_stall_stamps``), so a stall at the end of the mission (the
simulator is done) can be told from one during it.

**A robot outside cmas** (``external_robot`` true: ``cmas run --external-robots``, Gazebo or a
real robot; docs/real-robots.md). The odometry is the robot's: wall-clock stamps, in the robot's
own odometry frame (REP 105 ``<robot>/odom``), which starts at the robot's own origin.

- ``odom_topic`` / ``cmd_vel_topic`` (default ``odom`` / ``cmd_vel``, relative to the agent's
  namespace, or absolute: ``/tb3_0/odom``) name the robot's topics;
- ``cmd_vel_type``: ``Twist`` (the default) or ``TwistStamped`` (:mod:`cmas_common.command_types`),
  for a driver that takes that only (ROS 2 Jazzy's ``diff_drive_controller``). A TwistStamped is in
  the robot's base frame (the ``child_frame_id`` of its odometry, REP 105) and stamped with the
  stamp of the odometry it answers; a command that answers none (the watchdog's, the end's, the
  team stop's) is stamped now, since that driver drops a command whose stamp is older than its
  ``cmd_vel_timeout``;
- ``odom_origin`` = [x0, y0, yaw0]: where the odometry frame's origin sits in the world frame
  (``world_frame``, shared by the team); every pose is taken into the world frame
  (:func:`cmas_common.conversions.pose_in_world`) before the controller sees it;
- ``mission_start`` (s of ROS time, the stamps' clock): the mission's t = 0. Negative: not started
  yet; the agent decides nothing until it is set (``cmas run`` sets it on every agent at once,
  ``ros2 param set`` does as well). The agent's time is stamp - mission_start: states and
  tracking errors are stamped with it, as under cmas_sim;
- ``stop_after`` (s of mission time, 0: never): from then on the agent sends one zero command
  and decides nothing more;
- when it finishes (SIGINT, the end of the run) it sends a zero command, unless the last one was;
- it decides on the first odometry sample of each control period k (t in [k/rate, (k+1)/rate)),
  not one period after the last decision: wall-clock odometry at 100 Hz with jitter otherwise
  gives a decision every 20 or 30 ms (36 Hz measured), at 50 Hz every 20 or 40;
- its odometry subscription is best effort (:data:`cmas_common.qos.ROBOT_ODOM_QOS`: it hears a
  reliable or a best-effort driver), its ``cmd_vel`` reliable keep-last 10
  (:data:`cmas_common.qos.ROBOT_COMMAND_QOS`); the actuator limits (``v_max``, ``omega_max``) are
  applied by the agent itself, as always (no cmas simulator clips for the robot).

Every parameter is declared from :data:`cmas_common.agent_parameters.PARAMETERS` (a description,
unit and range each: ``ros2 param describe``); all but ``mission_start`` are read-only.

**The safety filter** (``safety.*``, :data:`cmas_common.agent_parameters.SAFETY`; on while
``safety.min_distance`` > 0) is the last step before a command is sent
(:class:`cmas_common.safety_layer.SafetyLayer`), after the actuator saturation, and holds the
limits itself. What it avoids: the robots reported on ``surroundings`` (cmas_msgs/Surroundings,
the simulator's range sensor), the static ``safety.obstacles`` and the ``safety.arena``. With a
lockstep source a decision waits for its own step's report (odometry and report may arrive in
either order: the result does not depend on it). Its activity goes to the statistics
(``safety``).

With the defaults (``external_robot`` false, ``mission_start`` 0, the identity origin) the agent
takes times and poses as the stamps and poses of its odometry.
"""

from __future__ import annotations

import functools
import math
import time
from typing import Any

from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Empty

from cmas_common.actuators import ActuatorLimits
from cmas_common.agent_parameters import PARAMETERS, SAFETY
from cmas_common.angles import HeadingUnwrapper
from cmas_common.atomic import write_json_atomic
from cmas_common.cdr import StateWire, odometry_pose, surroundings_read, twist_bytes
from cmas_common.command_types import command_class, command_message
from cmas_common.conversions import pose_in_world, seconds_after, seconds_since, time_msg
from cmas_common.decisions import (
    NO_ESTIMATE,
    AgentDecision,
    decision_due,
    decision_slot,
    sent_command,
    shared_estimate,
)
from cmas_common.declaration import declare
from cmas_common.delay_line import DelayLine
from cmas_common.publishers import CountingPublisher, publication_counts, wait_for_acknowledgements
from cmas_common.qos import DATA_QOS, PUBLISHED_QOS, ROBOT_COMMAND_QOS, ROBOT_ODOM_QOS
from cmas_common.readiness import MatchGate
from cmas_common.runner import Managed
from cmas_common.safety_layer import SafetyLayer, safety_layer_from_parameters
from cmas_common.scan import scan_circles, to_world
from cmas_common.slow_paths import slow_path
from cmas_common.team_stop import TEAM_STOP_QOS, TEAM_STOP_TOPIC
from cmas_common.wire import yaw_from_quaternion_components
from cmas_msgs.msg import AgentState, Surroundings

#: How a decision's status begins while a source has not been heard yet (cmas_follower.consensus)
START_WAIT = "waiting for "
#: Mission seconds a first wait goes unlogged: the start's wait lasts a control step
START_WAIT_QUIET_S = 1.0


class AgentNode(Managed, Node):
    """Base class: subclasses implement ``decide(t, pose) -> AgentDecision`` and may publish
    more topics (``after_publish``)."""

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        self.agent_id = self.get_namespace().strip("/") or node_name
        p = declare(self, PARAMETERS)
        self.agent_index = p["agent_index"]
        self.control_rate = p["control_rate"]
        self.world_frame = p["world_frame"]
        self.odom_timeout = p["odom_timeout"]
        self.stats_file = p["stats_file"]
        self.lockstep_source = p["lockstep_source"]
        self.limits = ActuatorLimits.from_parameters(p["v_max"], p["omega_max"])
        if self.control_rate <= 0:
            raise ValueError(f"control_rate: expected a positive rate in Hz, got {self.control_rate}")

        self.external_robot = p["external_robot"]
        self.odom_origin = self._origin(p["odom_origin"])
        self.mission_start_ns: int | None = None  # None: not started (external robot, mission_start < 0)
        self._set_mission_start(p["mission_start"])
        self.stop_after = p["stop_after"]
        if not math.isfinite(self.stop_after):
            raise ValueError(f"stop_after: expected seconds >= 0 (0: never), got {self.stop_after}")
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.mission_over = False
        self.last_command: tuple[float, float] | None = None
        self.final_zero_commands = 0  # zero commands sent at the end of the mission or since the team stop

        command_qos = ROBOT_COMMAND_QOS if self.external_robot else PUBLISHED_QOS
        self.cmd_vel_type = p["cmd_vel_type"]
        self.cmd_pub = CountingPublisher(self, command_class(self.cmd_vel_type), p["cmd_vel_topic"], command_qos)
        self.stamped = self.cmd_vel_type == "TwistStamped"
        self.base_frame: str | None = None  # the child_frame_id of the robot's odometry (read once)
        self.odom_stamp = (0, 0)  # (sec, nanosec) of the last odometry: the stamp of a TwistStamped answering it
        self.state_pub = CountingPublisher(self, AgentState, "state")
        self.publishers_counted = [self.cmd_pub, self.state_pub]
        odom_qos = ROBOT_ODOM_QOS if self.external_robot else DATA_QOS
        #: the agents' wire path: odometry read from its bytes, cmd_vel and a healthy state written
        #: into templates (cmas_common.cdr; the same messages); off with CMAS_SLOW_PATHS=agent-wire
        self.state_wire = (
            None if slow_path("agent-wire") else StateWire(self.world_frame, self.agent_id, int(self.agent_index))
        )
        if self.state_wire is None:
            odom = self.create_subscription(Odometry, p["odom_topic"], self._on_odom, odom_qos)
        else:
            odom = self.create_subscription(Odometry, p["odom_topic"], self._on_odom_bytes, odom_qos, raw=True)
        # ~/ready: the readers a run expects for each topic (0: none awaited, as on a real robot)
        self.gate = MatchGate()
        self.gate.expect_readers(self.cmd_pub.publisher, p["cmd_vel_readers"])
        self.gate.expect_readers(self.state_pub.publisher, p["state_readers"])
        self.gate.expect_writers(odom)
        self.gate.serve(self)
        self.endpoints_matched = not p["wait_for_readers"]  # latched by _matched: no decision before
        self.heading = HeadingUnwrapper()
        self.last_pose: tuple[float, float, float] | None = None  # the pose of the last odometry used
        self.odom_delay = DelayLine(p["odom_delay"])
        self.last_decision_time: float | None = None
        self.last_slot: int | None = None  # external robot: the control period k of the last decision
        self.last_odom_wall = time.monotonic()
        self.last_odom_stamp = 0.0  # simulated time of the last odometry: the agent's "now"
        self.odom_received = 0
        self.stopped_reason = ""  # non-empty while the agent holds a zero command
        self.stop_logged = False  # whether that stop was logged (the start's wait is not)
        self.decided = False  # whether it has driven once
        self.nan_odom = 0
        self.stalled = False  # no odometry for odom_timeout, noticed by the watchdog
        self.watchdog_stop_stamps: list[float] = []  # the zero commands the watchdog published
        self.odom_stall_stamps: list[float] = []  # the stalls it only logged (lockstep source)
        self.team_stop_at: float | None = None  # mission time of the last odometry when /cmas/stop came
        self.create_subscription(Empty, TEAM_STOP_TOPIC, self._on_team_stop, TEAM_STOP_QOS)
        self.team_stop_relay = self.create_publisher(Empty, TEAM_STOP_TOPIC, TEAM_STOP_QOS)
        safety = declare(self, SAFETY)
        self.safety = self._safety_layer(safety)
        self.pending: tuple[float, tuple[float, float, float]] | None = None  # a decision awaiting its report
        if self.safety is not None:
            self._safety_inputs(safety)
        # The watchdog runs on the steady clock: under use_sim_time a dead simulator stops the
        # simulated clock, and a sim-time watchdog would never fire.
        self.create_timer(
            max(self.odom_timeout / 4.0, 0.02), self._watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    # -- subclass interface -------------------------------------------------------------------
    def decide(self, t: float, pose: tuple[float, float, float]) -> AgentDecision:
        """The decision at simulated time ``t`` for the robot at ``pose`` = (x, y, unwrapped heading)."""
        raise NotImplementedError

    # -- the safety filter ---------------------------------------------------------------------
    def _safety_layer(self, p: dict[str, Any]) -> SafetyLayer | None:
        """The safety filter of the ``safety.*`` parameters (None while ``safety.min_distance`` is 0)."""
        layer = safety_layer_from_parameters(p, self.limits, self.control_rate, self.agent_id)
        if layer is not None:
            self.get_logger().info(f"safety filter on: {layer.filter!r}")
        return layer

    def _safety_inputs(self, p: dict[str, Any]) -> None:
        """What the filter avoids besides obstacles and arena: the simulator's reports of the robots
        around, the states of ``safety.state_sources`` (robots outside cmas) and a LaserScan."""
        sensed = self.create_subscription(Surroundings, "surroundings", self._on_surroundings, DATA_QOS, raw=True)
        if self.lockstep_source:
            self.gate.expect_writers(sensed)
        for robot in p["safety.state_sources"] or []:
            if robot and robot != self.agent_id:
                self.create_subscription(
                    AgentState, f"/{robot}/state", functools.partial(self._on_sensed_state, robot), DATA_QOS
                )
        self.scan_offset = tuple(float(v) for v in p["safety.scan_offset"])
        if len(self.scan_offset) != 3 or not all(math.isfinite(v) for v in self.scan_offset):
            raise ValueError(
                f"safety.scan_offset: expected [x, y, yaw] (m, m, rad), got {list(p['safety.scan_offset'])}"
            )
        if p["safety.scan_topic"]:
            self.create_subscription(LaserScan, p["safety.scan_topic"], self._on_scan, ROBOT_ODOM_QOS)

    def _on_sensed_state(self, robot: str, msg: AgentState) -> None:
        """Another robot's state: its pose for the filter (its healthy states only)."""
        assert self.safety is not None
        if msg.healthy and self.mission_start_ns is not None:
            self.safety.hear(robot, seconds_since(msg.header.stamp, 0), msg.x, msg.y, msg.heading)

    def _on_scan(self, msg: LaserScan) -> None:
        """A range scan: its returns as circles in the world, from the robot's last pose."""
        assert self.safety is not None
        if self.heading.value is None or self.last_pose is None:
            return
        circles = scan_circles(msg.angle_min, msg.angle_increment, msg.ranges, msg.range_min, msg.range_max)
        self.safety.scan(to_world(circles, self.last_pose, self.scan_offset))

    def _on_surroundings(self, data: bytes) -> None:
        """A report of the robots around (read from its bytes): kept for the filter; a decision
        waiting for it goes on."""
        assert self.safety is not None
        if self.mission_start_ns is None:
            return
        with_ids = self.safety.bodies is not None  # a team of different robots: who is who
        (sec, nanosec), x, y, heading, age, *ids = surroundings_read(data, ids=with_ids)
        stamp = seconds_after(sec, nanosec, self.mission_start_ns)  # as the odometry's
        self.safety.sense(stamp, x, y, heading, age, ids[0] if ids else ())
        if self.pending is not None and abs(self.pending[0] - stamp) < 1e-9:
            t, pose = self.pending
            self.pending = None
            self._decide(t, pose)

    def _awaits_report(self, t: float) -> bool:
        """In lockstep a decision waits for the step's own report of the surroundings, so that
        the result does not depend on which of the two messages arrived first."""
        if self.safety is None or not self.lockstep_source:
            return False
        stamp = self.safety.report_stamp
        return stamp is None or abs(stamp - t) >= 1e-9

    # -- a robot outside cmas: its frame, the mission's start and end --------------------------
    @staticmethod
    def _origin(values) -> tuple[float, float, float] | None:
        """``odom_origin`` as (x0, y0, yaw0); None for the identity (poses used as they come)."""
        origin = tuple(float(v) for v in values)
        if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
            raise ValueError(f"odom_origin: expected [x, y, yaw] (m, m, rad), finite, got {list(values)}")
        return None if origin == (0.0, 0.0, 0.0) else (origin[0], origin[1], origin[2])

    def _set_mission_start(self, seconds: float) -> None:
        if not math.isfinite(seconds):
            raise ValueError(f"mission_start: expected seconds of ROS time (negative: not started), got {seconds}")
        self.mission_start_ns = None if seconds < 0 else int(round(seconds * 1e9))

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """``mission_start`` may be set while the agent runs (that starts the mission); it can be
        set once, and never moved once the mission has started. Its type and range (a double
        within ROS time's span: no NaN) rclpy checks first, from its descriptor."""
        for parameter in parameters:
            if parameter.name != "mission_start":
                continue
            value = parameter.value
            if (
                self.mission_start_ns is not None
                and self.odom_received
                and int(round(value * 1e9)) != self.mission_start_ns
            ):
                return SetParametersResult(successful=False, reason="mission_start: the mission has started already")
            self._set_mission_start(float(value))
            if self.mission_start_ns is not None:
                self.get_logger().info(f"mission starts at {value:.3f} s (ROS time of the stamps)")
        return SetParametersResult(successful=True)

    def _end_mission(self, t: float) -> None:
        """``stop_after`` reached: one zero command, then nothing more is decided."""
        self.mission_over = True
        self.get_logger().info(f"mission over at t={t:.2f} s: zero command sent, holding the robot")
        self._zero_command()

    def _on_team_stop(self, _msg: Empty) -> None:
        """``/cmas/stop``: one zero command now (in lockstep: the answer to every odometry from
        now on, as the simulator takes one command a step), nothing decided from then on, and the
        stop sent on once (a second stop, or one after the mission's end, changes nothing)."""
        if self.team_stop_at is not None or self.mission_over:
            return
        self.team_stop_at = self.last_odom_stamp
        self.mission_over, self.pending = True, None
        zero = "zero commands from the next step" if self.lockstep_source else "zero command sent"
        self.get_logger().warn(
            f"team stop ({TEAM_STOP_TOPIC}) at t={self.last_odom_stamp:.2f} s: {zero}, deciding nothing more"
        )
        if not self.lockstep_source:
            self._zero_command()
        self.team_stop_relay.publish(Empty())

    def _zero_command(self) -> None:
        """A zero ``cmd_vel`` alone (no decision, so no state): the robot is left stopped."""
        self._send_command(0.0, 0.0, answers_odometry=False)
        self.last_command = (0.0, 0.0)
        self.final_zero_commands += 1

    def _send_command(self, v: float, omega: float, answers_odometry: bool = True) -> None:
        """``cmd_vel`` (v, omega) as ``cmd_vel_type`` (module docstring): a TwistStamped stamped
        with the last odometry's stamp if it answers it, else now; a Twist from its bytes on the
        wire path."""
        if self.stamped:
            sec, nanosec = self.odom_stamp if answers_odometry else self.get_clock().now().seconds_nanoseconds()
            stamp = Time(sec=sec, nanosec=nanosec)
            self.cmd_pub.publish(command_message(self.cmd_vel_type, v, omega, stamp, self.base_frame or ""))
        elif self.state_wire is not None:
            self.cmd_pub.publish(twist_bytes(v, omega))
        else:
            self.cmd_pub.publish(command_message(self.cmd_vel_type, v, omega))

    # -- plumbing ------------------------------------------------------------------------------
    def _on_odom(self, msg: Odometry) -> None:
        if self.base_frame is None:
            self.base_frame = msg.child_frame_id
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self._odometry(msg.header.stamp.sec, msg.header.stamp.nanosec, p.x, p.y, q.x, q.y, q.z, q.w)

    def _on_odom_bytes(self, data: bytes) -> None:
        if self.base_frame is None and self.stamped:  # the robot's base frame, once: a TwistStamped's frame
            self.base_frame = deserialize_message(data, Odometry).child_frame_id
        self._odometry(*odometry_pose(data))

    def _odometry(self, sec: int, nanosec: int, px: float, py: float, qx: float, qy: float, qz: float, qw: float):
        """An odometry's stamp, position and orientation: the decision of its control step, if due."""
        self.odom_received += 1
        if self.stalled:
            self.get_logger().info(f"odometry again after {time.monotonic() - self.last_odom_wall:.2f} s")
            self.stalled = False
        self.last_odom_wall = time.monotonic()
        self.odom_stamp = (sec, nanosec)
        if self.team_stop_at is not None and self.lockstep_source:  # stopped: the step's answer is zero
            self._send_command(0.0, 0.0)
            self.final_zero_commands += 1
            return
        if self.mission_start_ns is None or self.mission_over:
            return  # not started yet, or over: nothing to decide
        t = seconds_after(sec, nanosec, self.mission_start_ns)
        if t < 0:
            return  # odometry from before the mission's start
        self.last_odom_stamp = t
        if self.stop_after and t >= self.stop_after:
            self._end_mission(t)
            return
        values = (t, px, py, qx, qy, qz, qw)
        if not all(math.isfinite(v) for v in values):
            self.nan_odom += 1
            self.get_logger().error(
                f"non-finite odometry at t={t:.3f} s ({self.nan_odom} so far): holding a zero command",
                throttle_duration_sec=1.0,
            )
            self._stop(t, "non-finite odometry")
            return
        x, y, yaw = px, py, yaw_from_quaternion_components(qx, qy, qz, qw)
        if self.odom_origin is not None:
            x, y, yaw = pose_in_world(self.odom_origin, x, y, yaw)
        pose = self.odom_delay.push(t, (x, y, self.heading(yaw)))
        self.last_pose = pose
        if self.external_robot:  # wall-clock odometry jitters: one decision per control period's slot
            slot = decision_slot(t, self.control_rate)
            if self.last_slot is not None and slot <= self.last_slot:
                return
            self.last_slot = slot
        elif not decision_due(t, self.last_decision_time, self.control_rate):
            return  # faster odometry than the control rate: decide at the control rate only
        if not self._matched():
            return
        self.last_decision_time = t
        if self._awaits_report(t):
            self.pending = (t, pose)
            return
        self._decide(t, pose)

    def _decide(self, t: float, pose: tuple[float, float, float]) -> None:
        """Decide, saturate, filter (the last step) and publish the command of time ``t``."""
        decision = self.decide(t, pose)
        if not decision.ok:
            self._stop(t, decision.status, pose)
            return
        if self.stopped_reason and self.stop_logged:
            self.get_logger().info(f"driving again ({self.stopped_reason} cleared)")
        self.stopped_reason, self.stop_logged, self.decided = "", False, True
        v, omega = sent_command(decision, t, pose, self.limits, self.safety)
        estimate = shared_estimate(decision, pose, v, omega, leader=self.agent_index == 0)
        self._publish(
            t, pose, float(v), float(omega), decision.consensus_heading, decision.consensus_speed, True, "ok", estimate
        )

    def _matched(self) -> bool:
        """Whether the endpoints of ``~/ready`` are matched, with ``wait_for_readers`` (else
        true); until then nothing is decided. A run's clock starts only once every node's are,
        but a restarted agent (``cmas run --respawn`` sets it) gets odometry while the recorder is
        still discovering its new writers: what it sent before they were matched would be lost.
        Checked until true once."""
        if self.endpoints_matched:
            return True
        missing = self.gate.unmatched()
        if missing:
            self.get_logger().info("waiting for " + ", ".join(missing), throttle_duration_sec=1.0)
            return False
        self.endpoints_matched = True
        return True

    def _stop(self, t: float, reason: str, pose=None, fresh: bool = True) -> None:
        """Hold a zero command for ``reason`` (``fresh``: it answers the last odometry), logged
        once per reason, except the wait for a first state at the start (``waiting for j`` before
        the first drive, in the first :data:`START_WAIT_QUIET_S`: every follower's first step, as
        the team offline has it; its 2N log lines were a stall of about N ms at the clock's start)."""
        if reason != self.stopped_reason:
            self.stopped_reason, self.stop_logged = reason, False
        expected = not self.decided and reason.startswith(START_WAIT) and t < START_WAIT_QUIET_S
        if not self.stop_logged and not expected:
            self.get_logger().warn(f"stopping: {reason}")
            self.stop_logged = True
        pose = pose or (math.nan, math.nan, self.heading.value if self.heading.value is not None else math.nan)
        self._publish(t, pose, 0.0, 0.0, pose[2], 0.0, False, reason, fresh=fresh)

    def _watchdog(self) -> None:
        if (
            self.mission_start_ns is None
            or self.mission_over
            or self.stalled
            or not self.odom_received
            or time.monotonic() - self.last_odom_wall <= self.odom_timeout
        ):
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
            self._stop(self.last_odom_stamp, "stale odom", fresh=False)  # stamped at the last simulated time it saw

    def _publish(
        self, t, pose, v, omega, consensus_heading, consensus_speed, healthy, status, estimate=NO_ESTIMATE, fresh=True
    ):  # fmt: skip
        """The command and the state of time ``t``; ``fresh``: they answer the last odometry."""
        x, y, heading = float(pose[0]), float(pose[1]), float(pose[2])
        values = (x, y, heading, v, omega, float(consensus_heading), float(consensus_speed), *estimate)  # FIELDS
        self._send_command(v, omega, answers_odometry=fresh)
        if self.state_wire is not None and healthy and status == "ok":  # the wire path: the same messages
            self.state_pub.publish(self.state_wire.encode(t, *values))
        else:
            state = AgentState()
            state.header.stamp = time_msg(t)
            state.header.frame_id = self.world_frame
            state.agent_id, state.agent_index = self.agent_id, int(self.agent_index)
            for name, value in zip(StateWire.FIELDS, values, strict=True):
                setattr(state, name, value)
            state.healthy, state.status = healthy, status
            self.state_pub.publish(state)
        self.last_command = (v, omega)
        self.after_publish(t)

    def after_publish(self, t: float) -> None:
        """Hook for subclasses that publish more per decision (the leader's tracking error)."""

    def extra_stats(self) -> dict[str, Any]:
        """Hook for subclasses: more statistics for the stats file (the follower's network edges)."""
        return {}

    def finish(self) -> None:
        """Called once at shutdown: leave an external robot with a zero command, let the last
        messages be acknowledged, write statistics."""
        if self.external_robot and self.last_command not in (None, (0.0, 0.0)):
            self.get_logger().info("stopping: zero command to the robot")
            self._zero_command()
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
                    "external_robot": self.external_robot,
                    "mission_start_ns": self.mission_start_ns,
                    "final_zero_commands": self.final_zero_commands,
                    "team_stop": self.team_stop_at,
                }
                | ({"safety": self.safety.activity.as_dict()} if self.safety is not None else {})
                | self.extra_stats(),
            )
