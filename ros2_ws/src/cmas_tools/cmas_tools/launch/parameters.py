"""The nodes of a run, derived from a scenario: their parameters, topics and expected graph.

``cmas run`` writes these parameters to a ``--params-file`` for separate processes; the in-process
tests and tools hand the same ones to nodes built in one executor.
"""

from __future__ import annotations

from pathlib import Path

from rclpy.parameter import Parameter

from cmas_common import agent_parameters
from cmas_common.impairments import DIAGNOSTICS_TOPIC, ActuatorDisturbance
from cmas_common.parameters import Table, as_declared, flat_names
from cmas_common.slow_paths import slow_path
from cmas_common.team_stop import TEAM_STOP_TOPIC
from cmas_follower import follower_parameters
from cmas_follower.follower_parameters import NETWORK, SCHEDULE, channel_parameters
from cmas_leader import leader_parameters
from cmas_sim import sim_parameters, viz_node
from cmas_sim.viz_node import viz_edges
from cmas_tools.bag import recorder_node
from cmas_tools.scenario import FollowerSpec, LeaderSpec, Scenario
from cmas_tools.scenario_team import DEFAULT_FOOTPRINT


def node_parameters(
    scenario: Scenario,
    out: Path,
    gains: Path | None,
    duration: float,
    speed: float = 1.0,
    controller: str | None = None,
    allow_uncertified: bool = False,
    allow_clipping: bool = False,
    external: bool = False,
) -> dict:
    """The ROS parameters of every node of a run, by fully qualified node name, in the layout of
    a ``--params-file`` (``{node: {ros__parameters: {...}}}``). ``out`` receives statistics files
    and the bag; ``duration`` is the mission's, resolved (:meth:`Scenario.check_duration`). Every
    value has the type its node's parameter table declares (:func:`node_tables`), so rclpy takes
    it; a parameter the scenario does not set keeps the table's default.

    The simulator runs in lockstep at every ``speed`` (it waits for each control step's commands),
    and the agents are told so (``lockstep_source``): their odometry watchdog then logs a pause
    instead of sending a zero command the simulator would take for the step's answer.

    A scenario with a ``network:`` section gives each follower the channels of the edges it hears
    as ``network.seed`` and ``network.from.<source>.{delay,loss,duplicate}``
    (:meth:`cmas_common.impairments.NetworkSpec.parameters`); without one, no ``network.*``
    parameter is set and the followers take states as they arrive. A scenario with a
    ``graph_schedule:`` gives each follower its own view of it as ``graph_schedule.{times,
    sources, weights}`` (:meth:`cmas_follower.topology.FollowerSchedule.parameters`: flat arrays;
    the graph from t = 0 stays ``leader_weight`` / ``neighbours``), and its network channels are
    those of every source it hears in some graph. A robot's ``odom_delay`` goes to
    its agent, the actuator disturbances to the simulator (``disturbance.<key>``, one value per
    robot in ``robots`` order), each only when set.

    No agent runs under ``use_sim_time``: an agent's time is its odometry's stamp (the simulated
    time of the pose it answers) and its only timer, the watchdog, is on the steady clock, so
    the node's ROS clock is read by nothing, and under ``use_sim_time`` rclpy would deliver it every
    ``/clock`` (0.2 N of a step's 6.2 N + 1.2 deliveries; ``CMAS_SLOW_PATHS=agent-clock`` puts it
    back, for the A/B in docs/benchmarks.md).

    ``external`` (``cmas run --external-robots``): the robots are outside cmas, so there is no
    simulator and no ``/clock``; every node runs on wall-clock time (``use_sim_time`` false), the
    agents are told so (``external_robot``: no lockstep source, their watchdog stops the robot)
    and get their robot's topics, ``cmd_vel_type`` and odometry frame (``odom_origin``,
    :meth:`Scenario.external_robot`), ``mission_start`` -1 (not started: cmas run sets it once
    every robot's odometry flows) and ``stop_after`` the mission's duration."""
    lockstep = not external
    limits = {"v_max": scenario.v_max or 0.0, "omega_max": scenario.omega_max or 0.0}
    common: dict = {
        "use_sim_time": not external and slow_path("agent-clock"),
        "control_rate": scenario.control_rate,
        "world_frame": scenario.world_frame,
        "odom_timeout": scenario.safety["odom_timeout"],
        "lockstep_source": lockstep,
        **limits,
    }
    stats = out / "stats"
    params = {
        "/simulator": _simulator(scenario, stats, duration, speed, lockstep, limits),
        "/recorder": _recorder(scenario, out, stats, external),
    }
    leader = scenario.leader
    params[f"/{leader.id}/controller"] = {
        **common,
        "controller": controller or leader.controller,
        "gains_file": str(gains or ""),
        "allow_uncertified": bool(allow_uncertified or leader.allow_uncertified),
        "allow_clipping": bool(allow_clipping),
        "duration": float(duration),  # the span its gain file's scheduling box must cover
        **_leader(scenario, stats, external),
    }
    for f in scenario.followers:
        params[f"/{f.id}/controller"] = _follower(scenario, f, common, stats, external)
    _add_readiness(params, scenario, external, duration)
    if external:
        del params["/simulator"]
    params[f"/{leader.id}/controller"]["tracking_error_readers"] = expected_graph(scenario, external)[
        f"/{leader.id}/tracking_error"
    ][1]
    params["/cmas_viz"] = viz_parameters(scenario)
    tables = node_tables(scenario)
    return {name: {"ros__parameters": as_declared(tables[name], values)} for name, values in params.items()}


def viz_parameters(scenario: Scenario) -> dict:
    """The visualisation node's parameters: the robots and the graph's edges of the scenario
    (:attr:`Scenario.graph_edges`), for a run and for the replay of its bag alike."""
    return {
        "robots": scenario.robot_ids,
        "leader": scenario.leader.id,
        "edges": viz_edges(scenario.graph_edges),
        "world_frame": scenario.world_frame,
        "use_sim_time": False,
    }


def _leader(scenario: Scenario, stats: Path, external: bool) -> dict:
    """The leader's parameters that come from the scenario alone."""
    leader = scenario.leader
    return {
        "agent_index": 0,
        "reference": _reference(scenario),
        "stats_file": str(stats / f"{leader.id}.json"),
        **({"kanayama": leader.kanayama} if leader.kanayama else {}),
        **_odom_delay(leader),
        **_safety(scenario, False, external, leader.id),
    }


def _simulator(scenario: Scenario, stats: Path, duration: float, speed: float, lockstep: bool, limits: dict) -> dict:
    """The simulator's parameters; the actuator disturbances (``disturbance.<key>``, one value per
    robot in ``robots`` order) only when some robot has one."""
    values = {
        "robots": scenario.robot_ids,
        "initial_poses": [float(v) for pose in scenario.initial_poses for v in pose],
        "simulator": scenario.simulator,
        "friction": scenario.friction,
        "physics_rate": scenario.physics_rate,
        "control_rate": scenario.control_rate,
        "clock_rate": scenario.clock_rate,
        "duration": float(duration),
        "speed": float(speed),
        "lockstep": lockstep,
        "command_wait": scenario.safety["command_wait"],
        "cmd_timeout": scenario.safety["cmd_timeout"],
        "noise_position_std": scenario.noise["position_std"],
        "noise_heading_std": scenario.noise["heading_std"],
        "noise_seed": int(scenario.noise["seed"]),
        "world_frame": scenario.world_frame,
        "stats_file": str(stats / "simulator.json"),
        "min_odom_subscribers": 2,  # the agent and the recorder
        **limits,
        "v_accel_max": scenario.drive.v_accel_max or 0.0,
        "omega_accel_max": scenario.drive.omega_accel_max or 0.0,
        **_sensing(scenario),
    }
    specs: list[LeaderSpec | FollowerSpec] = [scenario.leader, *scenario.followers]
    if any(not spec.impairments.disturbance.none for spec in specs):
        for key in ActuatorDisturbance.KEYS:
            values[f"disturbance.{key}"] = [float(getattr(s.impairments.disturbance, key)) for s in specs]
    return values


def _own_limits(scenario: Scenario, robot: str) -> dict:
    """A robot's own ``v_max`` and ``omega_max`` where it has them (a team of different robots)."""
    body = scenario.team.bodies.get(robot)
    if body is None:
        return {}
    return {"v_max": body.limits.v_max or 0.0, "omega_max": body.limits.omega_max or 0.0}


def _bodies(scenario: Scenario) -> dict:
    """Every robot's limits and footprint, in ``robots`` order (a team of different robots): the
    simulator's ``robot_*`` and an agent's ``safety.robot_*``."""
    bodies = scenario.team.bodies
    if not bodies:
        return {}
    robots = scenario.robot_ids
    return {
        "robot_v_max": [float(bodies[r].limits.v_max or 0.0) for r in robots],
        "robot_omega_max": [float(bodies[r].limits.omega_max or 0.0) for r in robots],
        "robot_footprints": [float(bodies[r].footprint) for r in robots],
    }


def _sensing(scenario: Scenario) -> dict:
    """The simulator's contact count (always) and, with the safety filter, its range sensor."""
    safety = scenario.team.safety
    if safety is None:
        return {"footprint": DEFAULT_FOOTPRINT, **_bodies(scenario)}
    values: dict = {
        **_bodies(scenario),
        "footprint": safety.footprint,
        "sensing_range": safety.sensing_range,
        "sensing_delay": safety.sensing_delay,
        "sensing_loss": safety.sensing_loss,
        "sensing_seed": safety.sensing_seed,
    }
    if safety.obstacles:
        values["obstacles"] = [float(v) for circle in safety.obstacles for v in circle]
    return values


def _safety(scenario: Scenario, follower: bool, external: bool = False, robot: str = "") -> dict:
    """An agent's ``safety.*`` (none without the filter); the deadlock breaker is a follower's.
    With robots outside cmas (``external``) the filter is on unless the scenario turns it off
    (:meth:`TeamSpec.safety_for`), and avoids the other robots by their states on the network
    and what the robot's LaserScan shows (``external.robots.<id>.scan``)."""
    safety = scenario.team.safety_for(external)
    if safety is None:
        return {}
    bodies = scenario.team.bodies
    values: dict = {
        "min_distance": safety.min_distance,
        "body_radius": (bodies[robot].footprint if robot in bodies else safety.footprint) / 2,
        "look_ahead": safety.look_ahead,
        "look_aside": safety.look_aside,
        "barrier_gain": safety.barrier_gain,
        "localization_error": safety.localization_error,
        "deadlock_breaker": safety.deadlock_breaker and follower,
    }
    if safety.obstacles:
        values["obstacles"] = [float(v) for circle in safety.obstacles for v in circle]
    if safety.arena is not None:
        values["arena"] = [float(v) for v in safety.arena]
    if bodies:  # a team of different robots: who is how large and how fast
        values |= {"robots": list(scenario.robot_ids), **_bodies(scenario), "reference_footprint": safety.footprint}
    if external:
        values["state_sources"] = [other for other in scenario.robot_ids if other != robot]
        scan = scenario.external_robot(robot).scan_topic
        if scan:
            values["scan_topic"] = scan
    return {"safety": values}


def _team(scenario: Scenario, f: FollowerSpec) -> dict:
    """A follower's protocol, observer and place (only where they differ from the paper's)."""
    team = scenario.team
    values: dict = {}
    if team.protocol != "paper":
        values["protocol"] = team.protocol
    if team.observer:
        values |= {"observer": True, "observer_gain": team.observer_gain}
    if f.id in team.places:
        values["place"] = [float(v) for v in team.places[f.id]]
    return values


def _recorder(scenario: Scenario, out: Path, stats: Path, external: bool) -> dict:
    """The recorder's parameters: the run's topics into ``out/bag``."""
    values = {
        "output": str(out / "bag"),
        "topics": topics_of(scenario, external),
        "stats_file": str(stats / "recorder.json"),
        "use_sim_time": False,
    }
    if external:  # robots outside cmas never stop publishing odometry: the drain waits for the run's own topics
        values["drain_ignores"] = [odometry_topic(scenario, robot, True) for robot in scenario.robot_ids]
    return values


def _reference(scenario: Scenario) -> dict:
    """The leader's ``reference.*``: the scenario's, the waypoints flat (ROS arrays are flat)."""
    reference = dict(scenario.reference)
    if "waypoints" in reference:
        reference["waypoints"] = [float(v) for point in reference["waypoints"] for v in point]
    return reference


def _odom_delay(spec: LeaderSpec | FollowerSpec) -> dict:
    """A robot's ``odom_delay``, only when it has one."""
    return {"odom_delay": spec.impairments.odom_delay} if spec.impairments.odom_delay > 0 else {}


def _follower(scenario: Scenario, f: FollowerSpec, common: dict, stats: Path, external: bool = False) -> dict:
    """A follower's parameters: its graph from t = 0, its view of the graph schedule and the
    network channels of the sources it hears (each only with its section)."""
    values = {
        **common,
        "agent_index": scenario.follower_index(f.id),
        "leader_id": scenario.leader.id,
        "leader_weight": f.leader_weight,
        "neighbours": list(f.neighbours) or [""],
        "neighbour_weights": [float(w) for w in f.neighbours.values()] or [0.0],
        "initial_speed": f.initial_speed,
        "neighbour_timeout": scenario.safety["neighbour_timeout"],
        "stats_file": str(stats / f"{f.id}.json"),
        **_own_limits(scenario, f.id),
        **_safety(scenario, True, external, f.id),
        **_team(scenario, f),
    }
    if scenario.graph_schedule is not None:
        values["graph_schedule"] = scenario.graph_schedule.follower(f.id).parameters()
    if scenario.network is not None:
        values["network"] = scenario.network.parameters(f.id, scenario.sources_of(f.id))
        values["diagnostics_readers"] = 1  # the recorder
    return values | _odom_delay(f)


def _add_readiness(params: dict, scenario: Scenario, external: bool, duration: float) -> None:
    """Each agent's readers awaited before the clock starts (``~/ready``) and, ``external``, its
    robot's topics and command type, odometry frame, an unset ``mission_start`` and ``stop_after``."""
    graph = expected_graph(scenario, external)
    for robot in scenario.robot_ids:
        agent = params[f"/{robot}/controller"]
        agent["cmd_vel_readers"] = graph[command_topic(scenario, robot, external)][1]
        agent["state_readers"] = graph[f"/{robot}/state"][1]
        if external:
            robot_spec = scenario.external_robot(robot)
            agent["external_robot"] = True
            agent["odom_topic"], agent["cmd_vel_topic"] = robot_spec.odom_topic, robot_spec.cmd_vel_topic
            agent["cmd_vel_type"] = robot_spec.cmd_vel_type
            agent["odom_origin"] = [float(v) for v in robot_spec.odom_origin]
            agent["mission_start"] = -1.0
            agent["stop_after"] = float(duration)


def node_tables(scenario: Scenario) -> dict[str, Table]:
    """The parameter table of every node of a run of ``scenario``, by fully qualified name."""
    agent = (*agent_parameters.PARAMETERS, *agent_parameters.SAFETY)
    leader = (*agent, *leader_parameters.PARAMETERS, *leader_parameters.REFERENCE)
    follower = (*agent, *follower_parameters.PARAMETERS, *SCHEDULE, *NETWORK)
    tables: dict[str, Table] = {
        "/simulator": sim_parameters.PARAMETERS,
        "/recorder": recorder_node.PARAMETERS,
        "/cmas_viz": viz_node.PARAMETERS,
        f"/{scenario.leader.id}/controller": leader,
    }
    for f in scenario.followers:
        heard = scenario.sources_of(f.id) if scenario.network is not None else []
        tables[f"/{f.id}/controller"] = follower + tuple(spec for s in heard for spec in channel_parameters(s))
    return tables


def odometry_topic(scenario: Scenario, robot: str, external: bool = False) -> str:
    """A robot's odometry topic: ``/<robot>/odom``, or what the scenario's ``external:`` names."""
    return scenario.external_robot(robot).odom_topic if external else f"/{robot}/odom"


def command_topic(scenario: Scenario, robot: str, external: bool = False) -> str:
    """A robot's command topic: ``/<robot>/cmd_vel``, or what the scenario's ``external:`` names."""
    return scenario.external_robot(robot).cmd_vel_topic if external else f"/{robot}/cmd_vel"


def topics_of(scenario: Scenario, external: bool = False) -> list[str]:
    """The recorded topics, the team-wide stop's among them; ``external``: the robots' own odom and
    cmd_vel names, /tf_static (the odometry frames' origins), no /clock and no /tf (the drivers')."""
    topics = ["/tf_static"] if external else ["/clock", "/tf", "/tf_static"]
    topics.append(f"/{scenario.leader.id}/tracking_error")
    for robot in scenario.robot_ids:
        topics += [
            odometry_topic(scenario, robot, external),
            command_topic(scenario, robot, external),
            f"/{robot}/state",
        ]
    topics += network_topics(scenario) + surroundings_topics(scenario, external) + truth_topics(scenario, external)
    return topics + description_topics(scenario, external) + [TEAM_STOP_TOPIC]


def description_topics(scenario: Scenario, external: bool = False) -> list[str]:
    """Each simulated robot's URDF (std_msgs/String, transient local; cmas_sim.burger)."""
    return [] if external else [f"/{robot}/robot_description" for robot in scenario.robot_ids]


def truth_topics(scenario: Scenario, external: bool = False) -> list[str]:
    """Each robot's true pose (nav_msgs/Odometry) from a simulator whose ``odom`` is not the truth
    (``simulator: mujoco``: the wheel encoders')."""
    if scenario.simulator == "kinematic" or external:
        return []
    return [f"/{robot}/ground_truth" for robot in scenario.robot_ids]


def surroundings_topics(scenario: Scenario, external: bool = False) -> list[str]:
    """Each robot's ``surroundings`` (cmas_msgs/Surroundings) from the simulator's range sensor,
    with the safety filter only."""
    if scenario.team.safety is None or external:
        return []
    return [f"/{robot}/surroundings" for robot in scenario.robot_ids]


def network_topics(scenario: Scenario) -> list[str]:
    """The followers' per-edge channel reports (diagnostic_msgs/DiagnosticArray), with a ``network:``
    section only."""
    if scenario.network is None:
        return []
    return [f"/{f.id}/{DIAGNOSTICS_TOPIC}" for f in scenario.followers]


def expected_graph(scenario: Scenario, external: bool = False) -> dict[str, tuple[int, int]]:
    """topic -> (publishers, subscribers) that must be discovered before the clock starts; a
    follower subscribes to every source it hears in some graph (:meth:`Scenario.sources_of`).
    ``external``: each robot's odometry has its driver as publisher, its cmd_vel the agent and
    ``cmas run``'s own stop publisher (the zero command it sends last) as publishers and the
    robot and the recorder as subscribers; no /clock."""
    hearers = {robot: 0 for robot in scenario.robot_ids}
    for f in scenario.followers:
        for source in scenario.sources_of(f.id):
            hearers[source] += 1
    graph = {f"/{scenario.leader.id}/tracking_error": (1, 1)}
    for robot in scenario.robot_ids:
        graph[odometry_topic(scenario, robot, external)] = (1, 2)  # the agent and the recorder
        # the simulator (the robot) and the recorder; external: the agent and cmas run's stop
        graph[command_topic(scenario, robot, external)] = (2 if external else 1, 2)
        graph[f"/{robot}/state"] = (1, 1 + hearers[robot])
    for topic in network_topics(scenario):
        graph[topic] = (1, 1)  # the follower and the recorder
    for topic in surroundings_topics(scenario, external):
        graph[topic] = (1, 2)  # the simulator; the agent and the recorder
    for topic in truth_topics(scenario, external) + description_topics(scenario, external):
        graph[topic] = (1, 1)  # the simulator; the recorder
    if not external:
        graph["/clock"] = (1, 1)  # at least the recorder (sim-time nodes subscribe lazily)
        graph["/tf"] = graph["/tf_static"] = (1, 1)  # the simulator; the recorder
    return graph


def as_parameter_overrides(values: dict) -> list:
    """One node's ``ros__parameters`` mapping as rclpy ``Parameter`` overrides (nested keys dotted)."""
    return [Parameter(name, value=value) for name, value in flat_names(values).items()]
