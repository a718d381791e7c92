"""The simulator node: moves every robot (a backend, ``simulator``) and owns simulated time.

Publishes ``/clock`` (rosgraph_msgs/Clock) and, per robot, ``/<robot>/odom`` (nav_msgs/Odometry:
pose and body twist in REP 105's ``<robot>/odom``, child ``<robot>/base_footprint``), with the team's
``/tf`` (every odom -> base_footprint, one tf2_msgs/TFMessage per control step) and ``/tf_static``
(``world_frame`` -> each ``<robot>/odom``, the identity, and the URDF's fixed joints;
:mod:`cmas_sim.frames`), the wheel joints on ``/tf`` and each robot's URDF on
``/<robot>/robot_description`` (std_msgs/String, transient local); subscribes
``/<robot>/cmd_vel`` (geometry_msgs/Twist). Any node that speaks these topics can replace it (a
Gazebo model, a real robot's driver), like TurtleBot3's.

Backends (``simulator``, :mod:`cmas_sim.backends`): ``kinematic`` (default) integrates ideal
unicycles and its odometry is the truth; ``mujoco`` steps TurtleBot3 Burger-like robots in one
MuJoCo model, publishes as ``odom`` what their wheel encoders integrate (it drifts when they slip)
and the true pose on ``/<robot>/ground_truth`` (nav_msgs/Odometry in the world frame). Contacts and the
range sensor read the true poses; the odometry noise is added to ``odom`` only.

Time: physics steps of 1/physics_rate s (RK4, command held); at every control step (a whole
number of physics steps) it publishes every odometry, and ``/clock`` with every k-th of them
and with the last (``clock_rate`` = control_rate / k, default 10 Hz, see ``cmas_sim.rates``).
``speed`` paces simulated time at K times wall time (1 = real time, 0 = as fast as the nodes
answer). A robot whose last command is older than ``cmd_timeout`` s (simulated) is stopped:
nobody drives on stale commands. Waits for a call of ``~/start`` (std_srvs/Trigger) unless
``autostart`` is true, and stops itself after ``duration`` s.

Lockstep (``lockstep``, default on): after publishing a control step's odometry the simulator
integrates nothing until every robot answered it with one cmd_vel, so each command acts from the
instant of the odometry it answers, exactly as in the offline simulator. A robot's first command
after a step's odometry is its answer; any further one before the next step answers nothing and
is ignored (``extra_commands``). A robot that does not answer within ``command_wait`` s of wall
time is logged and the step goes on with its previous command (``commands_missing``).

Actuator disturbances (``disturbance.v_bias``, ``.omega_bias``, ``.slip``, ``.omega_slip``: one
value per robot, default none): the robot does ``cmas_common.impairments.disturb_command`` of its
(saturated) command, and its odometry shows what it did.

Statistics (``stats_file``, JSON): what it published, the simulated time reached and whether the
mission completed, per robot ``commands_received``, ``commands_missing``, ``extra_commands``,
``bad_commands`` (non-finite, ignored), and the pacing: ``control_steps`` published,
``late_steps`` (with ``speed`` > 0: steps published more than one control period of wall time,
1 / (control_rate * speed), after their deadline wall0 + t / speed), ``max_lag_s``, and the
``real_time_factor`` reached (simulated s / wall s, from the start to the last control step).
"""

from __future__ import annotations

import functools
import math
import sys
import time

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from cmas_common.actuators import AccelerationLimits, ActuatorLimits
from cmas_common.atomic import write_json_atomic
from cmas_common.cdr import OdometryWire, surroundings_bytes, twist_command
from cmas_common.conversions import time_msg
from cmas_common.declaration import declare
from cmas_common.impairments import ActuatorDisturbance, disturb_command
from cmas_common.publishers import CountingPublisher, publication_counts, wait_for_acknowledgements
from cmas_common.qos import DATA_QOS, TF_QOS, TF_STATIC_QOS
from cmas_common.runner import Managed, run_node
from cmas_common.slow_paths import slow_path
from cmas_msgs.msg import Surroundings
from cmas_sim.backends import make_team
from cmas_sim.burger import burger_urdf
from cmas_sim.frames import (
    TeamFrames,
    TransformsWire,
    base_frame,
    odom_frame,
    odometry_message,
    static_transforms_publisher,
    transforms_message,
)
from cmas_sim.rates import default_clock_rate, whole_ratio
from cmas_sim.sensing import ContactMonitor, RangeSensor
from cmas_sim.sim_parameters import PARAMETERS


class SimulatorNode(Managed, Node):
    def __init__(self, **kwargs):
        super().__init__("simulator", **kwargs)
        p = declare(self, PARAMETERS)
        self.robots = list(p["robots"])
        poses = list(p["initial_poses"])
        self.physics_rate = p["physics_rate"]
        self.control_rate = p["control_rate"]
        self.clock_rate = p["clock_rate"] if p["clock_rate"] is not None else default_clock_rate(self.control_rate)
        if p["duration"] is None:
            raise ValueError("duration: expected the mission's length in s (the simulator has no default)")
        self.duration = p["duration"]
        self.speed = p["speed"]
        self.lockstep = p["lockstep"]
        self.command_wait = p["command_wait"]
        self.cmd_timeout = p["cmd_timeout"]
        self.limits = ActuatorLimits.from_parameters(p["v_max"], p["omega_max"])
        self.robot_limits = self._robot_limits(p)
        self.drive = AccelerationLimits.from_parameters(p["v_accel_max"], p["omega_accel_max"])
        self.ramping = self.drive.limited  # read at every physics step
        self.position_std = p["noise_position_std"]
        self.heading_std = p["noise_heading_std"]
        self.rng = np.random.default_rng(p["noise_seed"])
        self.world_frame = p["world_frame"]
        self.stats_file = p["stats_file"]
        self.min_odom_subscribers = p["min_odom_subscribers"]
        autostart = p["autostart"]

        if len(poses) != 3 * len(self.robots):
            raise ValueError(
                f"initial_poses: expected {3 * len(self.robots)} numbers (x, y, heading per robot "
                f"of {self.robots}), got {len(poses)}"
            )
        self._check_steps()
        n = len(self.robots)
        self.disturbance = self._disturbances(p)  # key -> (n,) array; empty: no disturbance
        self._backend(p, np.array(poses, dtype=float).reshape(n, 3))
        self._commands(n)
        self.answered = np.zeros(n, dtype=bool)  # lockstep: who answered the current step
        self.control_steps = 0  # control steps published
        self.late_steps = 0  # of them, published more than one control period behind the pacing
        self.max_lag = 0.0  # s of wall time: the worst delay of a step behind its deadline
        self.wall_last = 0.0  # when the last control step was published
        self.step = 0
        self.awaiting: set[int] = set()
        self.published_wall = 0.0
        self.started = False
        self.done = False
        self.wall0 = 0.0

        self.clock_pub = CountingPublisher(self, Clock, "/clock")
        self.odom_pubs = [CountingPublisher(self, Odometry, f"/{r}/odom") for r in self.robots]
        # The wire path (default): odometry written into CDR templates, commands read from their
        # bytes; CMAS_SLOW_PATHS=sim-wire builds and reads messages (the same bytes, slower)
        self.raw_wire = not slow_path("sim-wire")
        self._frames()
        on_cmd = self._on_cmd_bytes if self.raw_wire else self._on_cmd
        self.cmd_subs = [
            self.create_subscription(Twist, f"/{r}/cmd_vel", functools.partial(on_cmd, i), DATA_QOS, raw=self.raw_wire)
            for i, r in enumerate(self.robots)
        ]
        self._sensing(p)
        self.create_service(Trigger, "~/start", self._on_start)
        # Wake twice per control period of wall time: advance() integrates every physics step that
        # is due at once, so waking at the physics rate would only cost CPU. With speed 0 the
        # commands drive the loop and the timer only watches for late answers.
        period = 0.01 if self.speed <= 0 else min(max(0.5 / (self.control_rate * self.speed), 0.001), 0.01)
        self.create_timer(period, self.advance)
        self.get_logger().info(
            f"simulating {n} robots ({self.simulator}), {self.duration:g} s at {self.physics_rate:g} Hz physics, "
            f"{self.control_rate:g} Hz odometry, {self.clock_rate:g} Hz /clock, speed {'max' if self.speed <= 0 else f'{self.speed:g}x'}, "
            f"lockstep {'on' if self.lockstep else 'off'}, limits {self._limits_text()}"
        )
        if autostart:
            self.start()

    def _commands(self, n: int) -> None:
        """The robots' commands: as received, as their drives ramp them, as applied; their times and counts."""
        self.commands = np.zeros((n, 2))  # as received (then saturated when applied)
        self.ramped = np.zeros((n, 2))  # what the drives made of them (the drives' ramp, before disturbances)
        self.applied = np.zeros((n, 2))  # what the robots did at the last physics step
        self.cmd_time = np.full(n, -math.inf)  # simulated time of each robot's last command
        self.stale = np.zeros(n, dtype=bool)
        self.commands_received = [0] * n
        self.commands_missing = [0] * n  # control steps that went on without the robot's answer
        self.extra_commands = [0] * n  # commands after the robot's answer to the current step
        self.bad_commands = [0] * n

    def _frames(self) -> None:
        """REP 105 frames (:mod:`cmas_sim.frames`): odometry in ``<robot>/odom``, the true pose in
        the world frame, both of ``<robot>/base_footprint``; /tf and /tf_static of the team."""
        self.odom_frames = [(odom_frame(r), base_frame(r)) for r in self.robots]
        self.truth_frames = [(self.world_frame, base_frame(r)) for r in self.robots]
        self.odom_wire = [OdometryWire(*frames) for frames in self.odom_frames]
        self.truth_wire = [OdometryWire(*frames) for frames in self.truth_frames]
        self.team_frames = TeamFrames(self.robots, self.world_frame)
        self.tf_wire = TransformsWire(self.team_frames.dynamic_pairs)
        self.tf_pub = CountingPublisher(self, TFMessage, "/tf", TF_QOS)
        self.tf_static_pub = static_transforms_publisher(self)
        self.description_pubs = [
            CountingPublisher(self, String, f"/{r}/robot_description", TF_STATIC_QOS) for r in self.robots
        ]

    def _backend(self, p: dict, poses: np.ndarray) -> None:
        """What moves the robots (``simulator``), and each robot's ``ground_truth`` publisher
        when its odometry is not the truth."""
        self.simulator = p["simulator"]
        self.team = make_team(self.simulator, poses, self.dt, p["friction"])
        self.ground_truth = self.simulator != "kinematic"
        self.max_drift = np.zeros(len(poses))  # m: the farthest each robot's odometry got from its true position
        self.truth_pubs = (
            [CountingPublisher(self, Odometry, f"/{r}/ground_truth") for r in self.robots] if self.ground_truth else []
        )

    def _limits_text(self) -> str:
        """The team's limits, or each robot's where they differ, and the drives' accelerations."""
        drive = f", drives {self.drive}" if self.drive.limited else ""
        if self.robot_limits is None:
            return f"{self.limits}{drive}"
        v_max, omega_max = self.robot_limits
        each = zip(self.robots, v_max, omega_max, strict=True)
        return ", ".join(f"{r} {v:g} m/s {w:g} rad/s" for r, v, w in each) + drive

    def _check_steps(self) -> None:
        """The physics, control and clock rates as whole ratios, and the mission's steps."""
        steps_per_control = whole_ratio(self.physics_rate, self.control_rate)
        controls_per_clock = whole_ratio(self.control_rate, self.clock_rate)
        if steps_per_control is None:
            raise ValueError(
                f"physics_rate ({self.physics_rate}) must be a positive whole multiple of "
                f"control_rate ({self.control_rate})"
            )
        if controls_per_clock is None:
            raise ValueError(
                f"clock_rate: expected control_rate ({self.control_rate}) divided by a whole number, "
                f"got {self.clock_rate}"
            )
        if self.duration <= 0:
            raise ValueError(f"duration: expected a positive number of seconds, got {self.duration}")
        self.dt = 1.0 / self.physics_rate
        self.steps_per_control = steps_per_control
        self.steps_per_clock = steps_per_control * controls_per_clock
        self.total_steps = int(round(self.duration * self.physics_rate))

    def _robot_limits(self, p: dict) -> tuple[np.ndarray, np.ndarray] | None:
        """Each robot's (v_max, omega_max) of a team of different robots (``robot_v_max``,
        ``robot_omega_max``, 0: none), or None: the team's limits for every robot."""
        if p["robot_v_max"] is None and p["robot_omega_max"] is None:
            return None
        n = len(self.robots)
        each = []
        for name in ("robot_v_max", "robot_omega_max"):
            values = np.asarray(p[name] if p[name] is not None else [0.0] * n, dtype=float)
            if len(values) != n or not np.isfinite(values).all() or (values < 0).any():
                raise ValueError(f"{name}: expected {n} numbers >= 0 (one per robot), got {values.tolist()}")
            each.append(np.where(values > 0, values, math.inf))
        return each[0], each[1]

    def _sensing(self, p: dict) -> None:
        """The contacts counted from the true poses, and each robot's ``surroundings`` report
        (cmas_msgs/Surroundings, with ``sensing_range`` > 0) for its safety filter."""
        n = len(self.robots)
        obstacles = list(p["obstacles"] or [])
        if len(obstacles) % 3:
            raise ValueError(f"obstacles: expected [x, y, r] concatenated, got {len(obstacles)} numbers")
        footprint = p["footprint"] if p["robot_footprints"] is None else list(p["robot_footprints"])
        if not isinstance(footprint, float) and (len(footprint) != n or min(footprint) <= 0):
            raise ValueError(f"robot_footprints: expected {n} positive numbers (one per robot), got {footprint}")
        self.contacts = (
            ContactMonitor(n, footprint, np.reshape(obstacles, (-1, 3)).tolist())
            if not isinstance(footprint, float) or footprint > 0
            else None
        )
        self.sensor = None
        self.surroundings_pubs: list[CountingPublisher] = []
        if p["sensing_range"] > 0:
            period = 1.0 / self.control_rate
            self.sensor = RangeSensor(
                n, p["sensing_range"], period, p["sensing_delay"], p["sensing_loss"], p["sensing_seed"]
            )
            self.surroundings_pubs = [CountingPublisher(self, Surroundings, f"/{r}/surroundings") for r in self.robots]

    def _publish_surroundings(self, t: float, stamp) -> None:
        """Each robot's report of the others within range (true poses, as the sensor reads them)."""
        assert self.sensor is not None
        for i, reading in enumerate(self.sensor.read(t, self.poses)):
            if self.raw_wire:  # written field by field (CMAS_SLOW_PATHS=sim-wire: built as a message)
                ids = [self.robots[k] for k in reading.index.tolist()]
                data = surroundings_bytes(t, self.world_frame, ids, reading.x, reading.y, reading.heading, reading.age)
                self.surroundings_pubs[i].publish(data)
                continue
            msg = Surroundings()
            msg.header.stamp, msg.header.frame_id = stamp, self.world_frame
            msg.agent_id = [self.robots[k] for k in reading.index.tolist()]
            msg.x, msg.y, msg.heading, msg.age = (
                a.tolist() for a in (reading.x, reading.y, reading.heading, reading.age)
            )
            self.surroundings_pubs[i].publish(msg)

    def _disturbances(self, p: dict) -> dict[str, np.ndarray]:
        """The ``disturbance.<key>`` given with a non-zero value, one value per robot."""
        n = len(self.robots)
        disturbance = {}
        for key in ActuatorDisturbance.KEYS:
            given = p[f"disturbance.{key}"]
            values = [0.0] * n if given is None else [float(v) for v in given]
            if len(values) != n:
                raise ValueError(
                    f"disturbance.{key}: expected {n} values (one per robot of {self.robots}), got {values}"
                )
            if any(values):
                disturbance[key] = np.array(values)
        return disturbance

    @property
    def sim_time(self) -> float:
        return self.step * self.dt

    # -- control ------------------------------------------------------------------------------
    def not_ready(self) -> list[str]:
        """What is not matched yet: an odometry without its ``min_odom_subscribers`` readers (the
        agent, the recorder) or a cmd_vel without its writer. Discovery matches each writer-reader
        pair on its own schedule; the graph showing a node is not enough."""
        missing = [
            f"{p.topic} ({p.publisher.get_subscription_count()}/{self.min_odom_subscribers} readers)"
            for p in self.odom_pubs
            if p.publisher.get_subscription_count() < self.min_odom_subscribers
        ]
        missing += [f"{s.topic_name} (no writer)" for s in self.cmd_subs if s.get_publisher_count() < 1]
        missing += [
            f"{p.topic} (no reader)"
            for p in (*self.surroundings_pubs, *self.truth_pubs, self.tf_pub)  # /tf_static: transient local
            if p.publisher.get_subscription_count() < 1
        ]
        if self.clock_pub.publisher.get_subscription_count() < 1:  # the recorder at least
            missing.append("/clock (no reader)")
        return missing

    def _on_start(self, request, response):
        """``~/start``: start the clock once every robot's odometry and command are matched."""
        missing = [] if self.started else self.not_ready()
        response.success = not self.started and not missing
        response.message = (
            "started"
            if response.success
            else "already running"
            if self.started
            else "not matched yet: " + ", ".join(missing)
        )
        if response.success:
            self.start()
        return response

    def start(self) -> None:
        if self.started:
            return
        self.started = True
        # world -> <robot>/odom (the identity) and the URDF's fixed joints; each robot's description
        frames = self.team_frames
        self.tf_static_pub.publish(transforms_message(0.0, frames.static_pairs, frames.static()))
        for robot, pub in zip(self.robots, self.description_pubs, strict=True):
            pub.publish(String(data=burger_urdf(robot)))
        self.wall0 = time.monotonic()
        self._publish_control_step()

    def _on_cmd_bytes(self, i: int, data: bytes) -> None:
        self._command(i, *twist_command(data))

    def _on_cmd(self, i: int, msg: Twist) -> None:
        self._command(i, msg.linear.x, msg.angular.z)

    def _command(self, i: int, v: float, omega: float) -> None:
        self.commands_received[i] += 1
        if not (math.isfinite(v) and math.isfinite(omega)):
            self.bad_commands[i] += 1
            self.get_logger().error(
                f"{self.robots[i]}: non-finite cmd_vel ({v}, {omega}) ignored", throttle_duration_sec=1.0
            )
            return
        if self.lockstep:
            if self.answered[i]:  # it answered this step already: this one answers no odometry
                self.extra_commands[i] += 1
                self.get_logger().warn(
                    f"t={self.sim_time:.2f} s: {self.robots[i]}: a second cmd_vel for one control step "
                    f"ignored ({self.extra_commands[i]} so far)",
                    throttle_duration_sec=5.0,
                )
                return
            self.answered[i] = True
        self.commands[i] = (v, omega)
        self.cmd_time[i] = self.sim_time
        self.awaiting.discard(i)
        if not self.awaiting:
            self.advance()

    def advance(self) -> None:
        """Integrate as far as the commands received and the pacing allow."""
        while self.started and not self.done:
            if self.awaiting:
                if time.monotonic() - self.published_wall < self.command_wait:
                    return
                missing = sorted(self.awaiting)
                for i in missing:
                    self.commands_missing[i] += 1
                self.get_logger().warn(
                    f"t={self.sim_time:.2f} s: no cmd_vel within {self.command_wait:g} s from "
                    f"{', '.join(self.robots[i] for i in missing)}; continuing",
                    throttle_duration_sec=5.0,
                )
                self.awaiting.clear()
            if self.step >= self.total_steps:
                self.done = True
                self.get_logger().info(f"mission complete at t={self.sim_time:.2f} s")
                return
            if self.speed > 0 and (self.step + 1) * self.dt > self.speed * (time.monotonic() - self.wall0):
                return
            self._physics_step()
            if self.step % self.steps_per_control == 0:
                self._publish_control_step()

    def _physics_step(self) -> None:
        stale = self.sim_time - self.cmd_time > self.cmd_timeout
        for i in np.flatnonzero(stale & ~self.stale):
            if self.cmd_time[i] > -math.inf:
                self.get_logger().warn(
                    f"{self.robots[i]}: last cmd_vel {self.sim_time - self.cmd_time[i]:.2f} s old: stopping it"
                )
        for i in np.flatnonzero(~stale & self.stale):
            self.get_logger().info(f"{self.robots[i]}: commands fresh again")
        self.stale = stale
        v, omega = np.where(stale, 0.0, self.commands[:, 0]), np.where(stale, 0.0, self.commands[:, 1])
        if self.robot_limits is None:
            v, omega = self.limits.saturate(v, omega)
        else:  # each robot its own
            v_max, omega_max = self.robot_limits
            v, omega = np.clip(v, -v_max, v_max), np.clip(omega, -omega_max, omega_max)
        if self.ramping:  # the robots start at rest
            v, omega = self.drive.ramp(self.ramped, v, omega, self.dt)
            self.ramped = np.column_stack([v, omega])
        if self.disturbance:
            v, omega = disturb_command(v, omega, **self.disturbance)
        self.applied = np.column_stack([v, omega])
        self.team.step(v, omega)
        self.step += 1

    @property
    def poses(self) -> np.ndarray:
        """(n, 3) the robots' true poses (heading unwrapped)."""
        return self.team.poses

    @property
    def control_period_wall(self) -> float:
        """One control period in wall time at the pacing (``speed`` > 0)."""
        return 1.0 / (self.control_rate * self.speed)

    def real_time_factor(self) -> float | None:
        """Simulated seconds per wall second from the start to the last control step published
        (None before a second step)."""
        wall = self.wall_last - self.wall0
        return self.sim_time / wall if self.started and wall > 0 else None

    def _publish_control_step(self) -> None:
        t = self.sim_time
        stamp = time_msg(t)
        self.control_steps += 1
        self.wall_last = time.monotonic()
        if self.speed > 0:
            lag = self.wall_last - (self.wall0 + t / self.speed)
            self.max_lag = max(self.max_lag, lag)
            if lag > self.control_period_wall:
                self.late_steps += 1
                self.get_logger().warn(
                    f"t={t:.2f} s: control step {lag * 1e3:.1f} ms behind real time x{self.speed:g} "
                    f"({self.late_steps} late so far)",
                    throttle_duration_sec=5.0,
                )
        if (
            self.step % self.steps_per_clock == 0 or self.step + self.steps_per_control > self.total_steps
        ):  # and the last
            self.clock_pub.publish(Clock(clock=stamp))
        if self.contacts is not None:
            self.contacts.update(t, self.poses)
        if self.sensor is not None:  # before the odometry: an agent's decision waits for both
            self._publish_surroundings(t, stamp)
        noise = np.zeros_like(self.poses)
        if self.position_std > 0 or self.heading_std > 0:
            noise = self.rng.normal(size=self.poses.shape) * [self.position_std, self.position_std, self.heading_std]
        odometry = self.team.odometry
        estimate = odometry.poses + noise
        transforms = self.team_frames.dynamic(estimate.tolist(), self.team.wheel_angles().tolist())
        if self.raw_wire:
            self.tf_pub.publish(self.tf_wire.encode(t, transforms))
        else:
            self.tf_pub.publish(transforms_message(t, self.team_frames.dynamic_pairs, transforms))
        self._publish_odometry(self.odom_pubs, self.odom_wire, self.odom_frames, t, estimate, odometry.twist)
        if self.ground_truth:
            self._publish_odometry(self.truth_pubs, self.truth_wire, self.truth_frames, t, self.poses, self.team.twist)
            drift = np.hypot(*(odometry.poses[:, :2] - self.poses[:, :2]).T)
            self.max_drift = np.maximum(self.max_drift, drift)
        self._await_step()

    def _publish_odometry(self, pubs, wires, frames, t: float, poses: np.ndarray, twist: np.ndarray) -> None:
        """Every robot's pose and body twist at time ``t`` on ``pubs`` (its odom or ground_truth,
        in ``frames``), written by ``wires`` (CMAS_SLOW_PATHS=sim-wire: built as messages)."""
        for i, (pose, body) in enumerate(zip(poses.tolist(), twist.tolist(), strict=True)):
            pubs[i].publish(
                wires[i].encode(t, *pose, *body) if self.raw_wire else odometry_message(t, frames[i], pose, body)
            )

    def _await_step(self) -> None:
        """Lockstep: wait for every robot's answer to the step just published."""
        if self.lockstep:
            self.answered[:] = False
            if self.step < self.total_steps:
                self.awaiting = set(range(len(self.robots)))
                self.published_wall = time.monotonic()

    def finish(self) -> None:
        publishers = [self.clock_pub, self.tf_pub, self.tf_static_pub, *self.odom_pubs, *self.truth_pubs]
        publishers += self.surroundings_pubs + self.description_pubs
        if not wait_for_acknowledgements(publishers):
            self.get_logger().warn("not every reader acknowledged the last messages")
        if self.stats_file:
            write_json_atomic(
                self.stats_file,
                {
                    "node": self.get_fully_qualified_name(),
                    "published": publication_counts(publishers),
                    "sim_time": self.sim_time,
                    "completed": self.done,
                    "duration": self.duration,
                    "speed": self.speed,
                    "lockstep": self.lockstep,
                    "simulator": self.simulator,
                    "commands_received": dict(zip(self.robots, self.commands_received)),
                    "commands_missing": dict(zip(self.robots, self.commands_missing)),
                    "extra_commands": dict(zip(self.robots, self.extra_commands)),
                    "bad_commands": dict(zip(self.robots, self.bad_commands)),
                    "control_steps": self.control_steps,
                    "late_steps": self.late_steps,
                    "max_lag_s": self.max_lag,
                    "real_time_factor": self.real_time_factor(),
                    "final_poses": {r: self.poses[i].tolist() for i, r in enumerate(self.robots)},
                }
                | self._drift_stats()
                | ({"contacts": self.contacts.as_dict(self.robots)} if self.contacts is not None else {}),
            )

    def _drift_stats(self) -> dict:
        """With a backend whose odometry is not the truth: each robot's odometry at the end and
        how far its position drifted from the true one (m, at the end and at worst)."""
        if not self.ground_truth:
            return {}
        odometry = self.team.odometry.poses
        final = np.hypot(*(odometry[:, :2] - self.poses[:, :2]).T)
        return {
            "final_odometry": {r: odometry[i].tolist() for i, r in enumerate(self.robots)},
            "odometry_drift": {
                r: {"final": float(final[i]), "max": float(self.max_drift[i])} for i, r in enumerate(self.robots)
            },
        }


def main(argv: list[str] | None = None) -> int:
    return run_node(SimulatorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
