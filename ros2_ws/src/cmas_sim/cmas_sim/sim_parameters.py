"""The simulator node's parameters (:class:`cmas_sim.sim_node.SimulatorNode`), as one table
(ROS-free: the scenario layer takes its defaults from here). The rates, limits and frame share
the agents' defaults (:mod:`cmas_common.agent_parameters`); ``duration`` has none (the mission
says), ``clock_rate`` none of its own (:func:`cmas_sim.rates.default_clock_rate` of the control
rate), and the actuator disturbances are given only when a robot has one."""

from __future__ import annotations

import math
from dataclasses import replace

from cmas_common import agent_parameters
from cmas_common.impairments import ActuatorDisturbance
from cmas_common.parameters import ParameterSpec, Table, spec_of

INF = math.inf


def _agents(name: str, description: str) -> ParameterSpec:
    """The agents' entry ``name`` (its default, unit and range) described for the simulator."""
    return replace(spec_of(agent_parameters.PARAMETERS, name), description=description)


_DISTURBANCE_UNITS = {"v_bias": "m/s", "omega_bias": "rad/s", "slip": "", "omega_slip": ""}

PARAMETERS: Table = (
    ParameterSpec("robots", ["leader"], "the ids of the robots simulated (their topics are /<id>/...)"),
    ParameterSpec(
        "simulator",
        "kinematic",
        "what moves the robots: kinematic (ideal unicycles) or mujoco (TurtleBot3 Burger-like robots with "
        "physics; odom from their wheel encoders, the true pose on ground_truth)",
        constraints="one of cmas_sim.backends.SIMULATORS",
    ),
    ParameterSpec("friction", 1.0, "simulator mujoco: the wheels' sliding friction on the floor", range=(0.0, INF)),
    ParameterSpec("initial_poses", [0.0, 0.0, 0.0], "x, y, heading of each robot in robots' order, flat", "m, m, rad"),
    ParameterSpec(
        "physics_rate",
        200.0,
        "integration steps per simulated second (a whole multiple of control_rate)",
        "Hz",
        (0.0, INF),
    ),
    _agents("control_rate", "odometry messages per simulated second, one per control step"),
    ParameterSpec(
        "clock_rate",
        None,
        "/clock messages per simulated second, control_rate divided by a whole number (default: cmas_sim.rates)",
        "Hz",
        (0.0, INF),
        kind="double",
    ),
    ParameterSpec("duration", None, "the mission's length; the node is done after it", "s", (0.0, INF), kind="double"),
    ParameterSpec("speed", 1.0, "simulated time per wall time (0: as fast as the nodes answer)", range=(0.0, INF)),
    ParameterSpec("lockstep", True, "integrate a control step only once every robot answered the last one"),
    ParameterSpec(
        "command_wait", 2.0, "lockstep: wall time waited for a robot's answer before going on", "s", (0.0, INF)
    ),
    ParameterSpec("cmd_timeout", 0.25, "a robot whose last command is older than this is stopped", "s", (0.0, INF)),
    _agents("v_max", "actuator limit on |v| of every robot (0: none)"),
    _agents("omega_max", "actuator limit on |omega| of every robot (0: none)"),
    ParameterSpec("v_accel_max", 0.0, "every robot's drive: limit on |dv/dt| (0: none)", "m/s^2", (0.0, INF)),
    ParameterSpec("omega_accel_max", 0.0, "every robot's drive: limit on |domega/dt| (0: none)", "rad/s^2", (0.0, INF)),
    ParameterSpec("noise_position_std", 0.0, "standard deviation of the odometry's position noise", "m", (0.0, INF)),
    ParameterSpec("noise_heading_std", 0.0, "standard deviation of the odometry's heading noise", "rad", (0.0, INF)),
    ParameterSpec("noise_seed", 0, "the seed of the odometry noise", range=(0, 2**63 - 1)),
    _agents("world_frame", "the frame of every odometry pose"),
    _agents("stats_file", "the JSON statistics written when the node finishes (empty: none)"),
    ParameterSpec(
        "min_odom_subscribers", 1, "readers of each odometry awaited before ~/start starts", range=(0, 2**31 - 1)
    ),
    ParameterSpec("autostart", False, "start at once instead of waiting for ~/start"),
    *(
        ParameterSpec(
            f"disturbance.{key}",
            None,
            f"the actuator disturbance {key}, one value per robot (absent: none)",
            _DISTURBANCE_UNITS.get(key, ""),
            kind="double_array",
        )
        for key in ActuatorDisturbance.KEYS
    ),
    ParameterSpec(
        "footprint",
        0.178,
        "a robot's diameter: two centres closer than this are a collision (0: not counted)",
        "m",
        (0.0, INF),
    ),
    ParameterSpec(
        "robot_footprints",
        None,
        "each robot's diameter in robots' order, a team of different robots (absent: footprint for all)",
        "m",
        kind="double_array",
    ),
    ParameterSpec(
        "robot_v_max",
        None,
        "each robot's limit on |v| in robots' order, a team of different robots (absent: v_max for all)",
        "m/s",
        kind="double_array",
    ),
    ParameterSpec(
        "robot_omega_max",
        None,
        "each robot's limit on |omega| in robots' order (absent: omega_max for all)",
        "rad/s",
        kind="double_array",
    ),
    ParameterSpec(
        "obstacles",
        None,
        "static circles [x, y, r] concatenated, for the collisions counted",
        "m",
        kind="double_array",
    ),
    ParameterSpec(
        "sensing_range", 0.0, "each robot's surroundings report the robots this close (0: no report)", "m", (0.0, INF)
    ),
    ParameterSpec("sensing_delay", 0.0, "the surroundings report the poses of this long ago", "s", (0.0, INF)),
    ParameterSpec("sensing_loss", 0.0, "the chance a reading is not refreshed at a step", range=(0.0, 0.999)),
    ParameterSpec("sensing_seed", 0, "the seed of the readings' losses", range=(0, 2**63 - 1)),
)
