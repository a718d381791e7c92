"""The parameters every agent node declares (:class:`cmas_common.agent_node.AgentNode`), as one
table (ROS-free: the scenario layer takes its defaults from here)."""

from __future__ import annotations

import math

from cmas_common.parameters import ROS_TIME_SPAN_S, ParameterSpec, Table

INF = math.inf
#: A count of readers a run awaits (0: none).
READERS = (0, 2**31 - 1)
#: The messages an agent can send on cmd_vel (``cmd_vel_type``; :mod:`cmas_common.command_types`).
CMD_VEL_TYPES = ("Twist", "TwistStamped")

PARAMETERS: Table = (
    ParameterSpec("agent_index", 0, "the robot's index in the team (0: the leader), sent in its states", range=READERS),
    ParameterSpec("control_rate", 50.0, "decisions per second (positive)", "Hz", (0.0, INF)),
    ParameterSpec("world_frame", "world", "the frame of every pose and state the team shares"),
    ParameterSpec(
        "odom_timeout", 0.5, "wall time without odometry before the watchdog acts (positive)", "s", (0.0, INF)
    ),
    ParameterSpec("stats_file", "", "the JSON statistics written when the node finishes (empty: none)"),
    ParameterSpec(
        "lockstep_source",
        False,
        "the odometry comes from a lockstep simulator: a stall is logged and counted, no zero command sent",
    ),
    ParameterSpec("v_max", 0.0, "actuator limit on |v| applied to every command (0: none)", "m/s", (0.0, INF)),
    ParameterSpec(
        "omega_max", 0.0, "actuator limit on |omega| applied to every command (0: none)", "rad/s", (0.0, INF)
    ),
    ParameterSpec("external_robot", False, "the robot is outside cmas (Gazebo or a real robot): wall-clock odometry"),
    ParameterSpec(
        "odom_origin",
        [0.0, 0.0, 0.0],
        "[x0, y0, yaw0]: where the odometry frame's origin sits in the world frame",
        "m, m, rad",
        constraints="three finite numbers",
    ),
    ParameterSpec(
        "mission_start",
        0.0,
        "ROS time of the mission's t = 0 (negative: not started); may be set once while the node runs",
        "s",
        (-ROS_TIME_SPAN_S, ROS_TIME_SPAN_S),
        read_only=False,
        constraints="not moved once the mission has started",
    ),
    ParameterSpec(
        "stop_after",
        0.0,
        "mission time after which one zero command is sent and nothing decided (0: never)",
        "s",
        (0.0, INF),
    ),
    ParameterSpec("odom_topic", "odom", "the robot's odometry topic (relative to the namespace, or absolute)"),
    ParameterSpec("cmd_vel_topic", "cmd_vel", "the robot's command topic (relative to the namespace, or absolute)"),
    ParameterSpec(
        "cmd_vel_type",
        "Twist",
        "the message the robot takes on cmd_vel: Twist, or TwistStamped (Jazzy's diff_drive_controller)",
        constraints=" or ".join(CMD_VEL_TYPES),
    ),
    ParameterSpec("cmd_vel_readers", 0, "readers of cmd_vel awaited before ~/ready says matched", range=READERS),
    ParameterSpec("state_readers", 0, "readers of state awaited before ~/ready says matched", range=READERS),
    ParameterSpec(
        "wait_for_readers",
        False,
        "decide nothing until ~/ready's readers and writers are matched (a restarted agent)",
    ),
    ParameterSpec(
        "odom_delay", 0.0, "the agent decides on the newest odometry stamped at least this long ago", "s", (0.0, INF)
    ),
)

#: The safety filter (:mod:`cmas_common.safety`; off while ``safety.min_distance`` is 0).
SAFETY: Table = (
    ParameterSpec(
        "safety.min_distance",
        0.0,
        "centre-to-centre distance the filter keeps from every robot (0: off)",
        "m",
        (0.0, INF),
    ),
    ParameterSpec("safety.body_radius", 0.0, "the robot's radius against obstacles and the arena", "m", (0.0, INF)),
    ParameterSpec("safety.look_ahead", 0.05, "l: the filtered point's distance ahead of the axle", "m", (0.0, INF)),
    ParameterSpec("safety.look_aside", 0.05, "d: the filtered point's offset to the robot's right", "m", (0.0, INF)),
    ParameterSpec("safety.barrier_gain", 10.0, "gamma: h' >= -gamma h (at most the control rate)", "1/s", (0.0, INF)),
    ParameterSpec(
        "safety.localization_error", 0.0, "how far a robot's own pose may be off (each robot's)", "m", (0.0, INF)
    ),
    ParameterSpec(
        "safety.obstacles",
        None,
        "static circles, [x, y, r] concatenated",
        "m",
        kind="double_array",
        constraints="a multiple of three numbers, r > 0",
    ),
    ParameterSpec(
        "safety.arena",
        None,
        "[x_min, x_max, y_min, y_max] the robot stays inside (absent: none)",
        "m",
        kind="double_array",
        constraints="four numbers, x_min < x_max, y_min < y_max",
    ),
    ParameterSpec("safety.deadlock_breaker", False, "circulate by the right-hand rule when stuck against a barrier"),
    ParameterSpec(
        "safety.neighbour_v_max",
        0.0,
        "the other robots' largest |v|, for their margins (0: this robot's)",
        "m/s",
        (0.0, INF),
    ),
    ParameterSpec(
        "safety.neighbour_omega_max", 0.0, "the other robots' largest |omega| (0: this robot's)", "rad/s", (0.0, INF)
    ),
    ParameterSpec(
        "safety.state_sources",
        None,
        "robots whose states (/<id>/state) the filter avoids, robots outside cmas (absent: none)",
        kind="string_array",
    ),
    ParameterSpec("safety.scan_topic", "", "a sensor_msgs/LaserScan whose returns the filter avoids (empty: none)"),
    ParameterSpec(
        "safety.scan_offset",
        [0.0, 0.0, 0.0],
        "[x, y, yaw] of the scanner in the robot's frame",
        "m, m, rad",
        constraints="three finite numbers",
    ),
    ParameterSpec(
        "safety.robots",
        None,
        "a team of different robots: every robot's id, for the robot_* arrays (absent: all alike)",
        kind="string_array",
    ),
    ParameterSpec(
        "safety.robot_footprints",
        None,
        "each robot's diameter, in robots' order",
        "m",
        kind="double_array",
        constraints="one positive number per robot",
    ),
    ParameterSpec(
        "safety.robot_v_max", None, "each robot's limit on |v|, in robots' order", "m/s", kind="double_array"
    ),
    ParameterSpec(
        "safety.robot_omega_max", None, "each robot's limit on |omega|, in robots' order", "rad/s", kind="double_array"
    ),
    ParameterSpec(
        "safety.reference_footprint",
        0.0,
        "the footprint min_distance is meant for: robots keep min_distance - it between their bodies",
        "m",
        (0.0, INF),
    ),
)
