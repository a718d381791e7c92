"""The phases of a run: plan, spawn the team, start the runner's own node, supervise the
mission, stop the team; then its accounting (:mod:`cmas_tools.commands.run.accounting`).

Recorder, simulator, leader and followers start on one ROS domain, as separate processes
(``--layout per-robot``, the default), as nodes of one process (``one-process``; ``--one-process``
says the same), or with the agents spread over K processes in contiguous blocks, the simulator and
the recorder in the first (``--processes K``, or ``--layout grouped``: K = the usable cores, at
most the agents; ``CMAS_GROUPED_PLACEMENT=apart|together`` puts them each alone or both in a
process of their own, to compare); the same nodes, names, namespaces, topics and parameters in
every layout (:func:`cmas_tools.launch.processes.plan_processes`). The runner waits until every
node has discovered its peers, starts the simulated clock, shows progress, and stops everything
in order (the simulator's process, the agents', the recorder's last, so the bag holds every
message). A process that dies stops the run, naming it, the nodes it held and quoting its log;
with ``--respawn`` (per-robot layout) a dead agent is restarted instead, and the scenario's
scheduled faults (``faults:``, kills at simulated times) are applied (docs/reliability.md).
The node processes get ``<out>/fastdds.xml``, a Fast DDS profile with 0.2 s heartbeats, so each
node's wait for its last messages' acknowledgements at its end is short (a profile of the user's
own is left alone: :mod:`cmas_tools.launch.dds_profile`).
Ctrl-C (or SIGTERM, SIGHUP) still leaves a finalized bag.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from cmas_common.atomic import write_text_atomic
from cmas_msgs.msg import AgentState
from cmas_tools.commands.run.accounting import account
from cmas_tools.commands.run.options import RunOptions
from cmas_tools.launch import dds_profile, external, hosts, middleware
from cmas_tools.launch.parameters import expected_graph, node_parameters
from cmas_tools.launch.processes import (
    COMPLETE,
    INTERRUPTED,
    RECORDER,
    SIMULATOR,
    Child,
    CpuMeter,
    Ending,
    Faults,
    Outcome,
    RunError,
    close_ros,
    plan_processes,
    spawn,
    spawn_plan,
    stop,
)
from cmas_tools.launch.supervision import (
    PublisherWatch,
    TeamStopWatch,
    start_simulation,
    supervise,
    wait_for_graph,
)
from cmas_tools.live.foxglove_bridge import bridge_parameters, spawn_bridge
from cmas_tools.scenario import Scenario
from cmas_tools.signals import interrupt_for, interrupt_name, signals_deferred
from cmas_tools.usage import UsageError


@dataclass(frozen=True)
class RunFiles:
    """What :func:`plan_run` wrote and settled before anything starts: the nodes' parameters (and
    their file), the logs' folder, the environment every node process gets."""

    out: Path
    params_file: Path
    logs: Path
    parameters: dict
    env: dict[str, str]


@dataclass
class Team:
    """The node processes started so far (the stop phase stops them all, however far the spawn
    went), and which of them holds the simulator and the recorder."""

    children: list[Child] = field(default_factory=list)
    simulator: Child | None = None
    recorder: Child | None = None


@dataclass
class Runner:
    """cmas run's own ROS node and what it holds: the context, the executor, the clock it heard,
    the faults it applies (``--respawn``), its link to external robots and its service clients."""

    context: rclpy.context.Context | None = None
    node: Node | None = None
    executor: SingleThreadedExecutor | None = None
    progress: dict = field(default_factory=lambda: {"t": 0.0})
    faults: Faults | None = None  # --respawn: the scheduled kills and the restarts
    link: external.RobotLink | None = None  # --external-robots: the odometry watch and zero commands
    team_stop: TeamStopWatch | None = None  # /cmas/stop: heard, and recorded from the start
    start_client: object = None
    ready_clients: list = field(default_factory=list)


@dataclass
class Course:
    """How the run went, as the phases learn it: the outcome (interrupted until supervise says
    otherwise), the signal that interrupted it, a signal that arrived while the nodes stopped after
    the mission, the mission's wall time and CPU at its start and end, the mission's t = 0 beside
    external robots (ROS time, s), and the other hosts' failures (``--hosts``)."""

    wall_start: float
    outcome: Outcome = INTERRUPTED
    interrupted: KeyboardInterrupt | None = None  # Ctrl-C, or SIGTERM / SIGHUP (usage.SignalInterrupt)
    signal_during_close: str | None = None
    mission: dict = field(default_factory=dict)
    mission_start: float | None = None
    remote_errors: list[str] = field(default_factory=list)


def execute(scenario: Scenario, options: RunOptions, out: Path, gains: Path | None) -> int:
    """The run's phases: plan (parameters, files, environment), spawn, start, supervise, stop,
    account. A host of a multi-host run that is not the main one runs its agents only."""
    files = plan_run(scenario, options, out, gains)
    multihost = options.multihost
    if multihost is not None and not multihost.is_main:  # this host's agents only; the main host keeps the run
        plans = hosts.local_plans(multihost, scenario, options.layout)
        return hosts.run_member(
            multihost,
            scenario,
            plans,
            options.mission_duration,
            options.domain_id,
            files.params_file,
            files.logs,
            files.env,
            options.startup_timeout,
        )
    print(
        f"run: watch it with ROS_DOMAIN_ID={options.domain_id} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={files.env['ROS_AUTOMATIC_DISCOVERY_RANGE']} ros2 topic list"
    )
    team, runner, course = Team(), Runner(), Course(wall_start=time.monotonic())
    try:
        spawn_team(scenario, options, files, team)
        start_runner(scenario, options, files, runner)
        course.outcome = supervise_mission(scenario, options, files, team, runner, course)
    except RunError as exc:  # it could not start: the nodes are stopped below, the run is failed
        course.outcome = Outcome(Ending.FAILED, str(exc))
    except KeyboardInterrupt as exc:
        course.interrupted = exc
        if mission_ended(team.simulator, course.outcome):  # the mission is whole: only its close is hurried
            course.outcome, course.signal_during_close = COMPLETE, interrupt_name(exc)
        else:
            print(
                f"\nrun: interrupted by {interrupt_name(exc)}: stopping the nodes and finalizing the bag",
                file=sys.stderr,
            )
    finally:
        stop_team(options, out, team, runner, course)
    return account(scenario, options, files, gains, team, runner, course)


def plan_run(scenario: Scenario, options: RunOptions, out: Path, gains: Path | None) -> RunFiles:
    """The nodes' parameters and the logs' folder written, the environment settled: this
    process's own (the nodes' logs; a hosts file's static peers and discovery range) applied to it
    before its rclpy.init, and every node's. Says what the run is."""
    duration = options.mission_duration
    logs = out / "logs"
    params_file = out / "params.yaml"
    parameters = node_parameters(
        scenario,
        out,
        gains,
        duration,
        options.speed,
        options.controller,
        options.allow_uncertified,
        allow_clipping=options.allow_clipping,
        external=options.external_robots,
    )
    if options.foxglove:  # the live view's node (cmas_tools.live.foxglove_bridge)
        parameters["/foxglove_bridge"] = {
            "ros__parameters": bridge_parameters(options.foxglove_host, options.foxglove_port)
        }
    try:
        logs.mkdir(parents=True, exist_ok=True)
        write_text_atomic(params_file, yaml.safe_dump(parameters, sort_keys=False))
        dds = dds_profile.profile_environment(out, os.environ)  # short heartbeats: a quick, complete stop
    except OSError as exc:  # e.g. a full disk: nothing was started, and nothing is left
        shutil.rmtree(out, ignore_errors=True)
        raise UsageError(f"--out: cannot write to {out}: {exc.strerror}") from None
    own = middleware.ros_log_environment(out, os.environ)  # the nodes' and this process's rclpy.init
    if options.multihost is not None:  # the other hosts as static peers, the file's discovery range
        own = {**own, **options.multihost.environment}
    os.environ.update(own)
    env = {
        **os.environ,
        **dds,
        "ROS_DOMAIN_ID": str(options.domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
        "PYTHONUNBUFFERED": "1",
    }
    clock = "of the robots' wall-clock time" if options.external_robots else "simulated"
    print(f"run: {scenario.name}: {len(scenario.robot_ids)} robots, {duration:g} s {clock}, output {out}")
    if options.multihost is not None:
        print("\n".join(hosts.describe(options.multihost, scenario)), flush=True)
    return RunFiles(out, params_file, logs, parameters, env)


def spawn_team(scenario: Scenario, options: RunOptions, files: RunFiles, team: Team) -> None:
    """Start the layout's node processes (this host's, with ``--hosts``; no simulator beside
    external robots), the viz node and the live view, each appended to ``team`` as it starts."""
    # still only topics between the nodes, whichever process holds them; a process holding
    # the recorder gets SIGINT if cmas run dies (it closes the bag), any other SIGKILL
    plans = plan_processes(scenario, options.layout, options.processes, options.placement)
    if options.external_robots:  # the robots are outside cmas: no simulator
        plans = [plan for plan in plans if SIMULATOR not in plan.nodes]
    if options.multihost is not None:
        plans = hosts.local_plans(options.multihost, scenario, options.layout)
    for plan in plans:
        child = spawn_plan(plan, files.params_file, files.logs, files.env)
        team.children.append(child)
        team.simulator = child if SIMULATOR in child.nodes else team.simulator
        team.recorder = child if RECORDER in child.nodes else team.recorder
    if not options.no_viz:
        team.children.append(spawn("viz", "cmas_sim.viz_node", "/", files.params_file, files.logs, files.env))
        team.children[-1].nodes = ("/cmas_viz",)
    if options.foxglove:  # one more process: it subscribes raw and forwards to foxglove-sdk's server
        team.children.append(spawn_bridge(files.params_file, files.logs, files.env))
        print(
            f"run: live view on ws://{options.foxglove_host}:{options.foxglove_port} (Foxglove or Lichtblick: open a "
            "Foxglove WebSocket connection; layout docs/foxglove-layout.json)",
            flush=True,
        )
    assert team.simulator is not None or options.external_robots, "every layout holds the simulator"
    assert team.recorder is not None, "every layout holds the recorder"


def start_runner(scenario: Scenario, options: RunOptions, files: RunFiles, runner: Runner) -> None:
    """cmas run's own node on the run's domain: the clock it hears (progress, scheduled faults),
    the followers' states (a restart's speed), the simulator's start and every node's ready."""
    runner.context = rclpy.context.Context()
    rclpy.init(context=runner.context, domain_id=options.domain_id)
    node = runner.node = Node("cmas_run", context=runner.context)
    runner.executor = SingleThreadedExecutor(context=runner.context)
    runner.executor.add_node(node)
    kills = [(f.robot, f.at) for f in scenario.faults if f.kind == "kill"]
    progress = runner.progress
    if show_progress(options) or options.respawn:  # otherwise the runner stays off /clock: no needless wake-ups

        def on_clock(m) -> None:
            progress["t"] = m.clock.sec + 1e-9 * m.clock.nanosec

        node.create_subscription(Clock, "/clock", on_clock, qos_profile_sensor_data)
    if options.respawn:  # a follower restarts from the speed it last published
        faults = runner.faults = Faults(files.params_file, files.logs, files.env, kills, respawn=True)
        for f in scenario.followers:

            def on_state(m, robot=f.id) -> None:
                faults.speeds[robot] = float(m.consensus_speed)

            node.create_subscription(AgentState, f"/{f.id}/state", on_state, qos_profile_sensor_data)
    runner.team_stop = TeamStopWatch(node)
    runner.start_client = node.create_client(Trigger, "/simulator/start")
    runner.ready_clients = [
        (name, node.create_client(Trigger, f"{name}/ready"))
        for name in ["/recorder", *(f"/{robot}/controller" for robot in scenario.robot_ids)]
    ]


def show_progress(options: RunOptions) -> bool:
    return options.progress == "on" or (options.progress == "auto" and sys.stdout.isatty())


def supervise_mission(
    scenario: Scenario, options: RunOptions, files: RunFiles, team: Team, runner: Runner, course: Course
) -> Outcome:
    """Wait until every node has discovered its peers (every host's, with ``--hosts``), start
    the clock (or, beside external robots, the mission), and supervise it to its end; the
    mission's wall time and CPU at its start and end go into ``course``."""
    node, executor = runner.node, runner.executor
    assert node is not None and executor is not None
    duration, timeout = options.mission_duration, options.startup_timeout
    graph = expected_graph(scenario, options.external_robots)
    if options.external_robots:  # beside robots outside cmas (cmas_tools.launch.external)
        link = runner.link = external.RobotLink(node, scenario)
        outcome, course.mission_start = external.run_mission(
            node,
            executor,
            scenario,
            graph,
            team.children,
            link,
            runner.ready_clients,
            duration,
            timeout,
            course.mission,
            runner.team_stop,
        )
        return outcome
    simulator, multihost = team.simulator, options.multihost
    assert simulator is not None
    if multihost is not None:  # every host's nodes first: a missing host is named
        hosts.wait_for_nodes(node, executor, multihost, scenario, team.children, timeout)
        hosts.check_parameters(node, executor, multihost, scenario, files.parameters, min(10.0, timeout))
    wait_for_graph(node, executor, graph, team.children, timeout, runner.start_client)
    watch = PublisherWatch(node, graph)  # this run's publishers; any other later contaminates it
    start_simulation(executor, runner.start_client, team.children, timeout, runner.ready_clients)
    count = len(team.children)
    print(
        f"run: started: every node discovered its peers in {time.monotonic() - course.wall_start:.1f} s "
        f"({count} process{'es' if count != 1 else ''}, {layout_text(options.layout, team.children)})",
        flush=True,
    )
    meter = CpuMeter(team.children)
    course.mission["start"] = (time.monotonic(), meter.read(), meter.by_child())
    outcome = supervise(
        executor,
        team.children,
        simulator,
        duration,
        runner.progress,
        show_progress(options),
        meter,
        watch,
        runner.faults,
        runner.team_stop,
    )
    course.mission["end"] = (time.monotonic(), meter.read(), meter.by_child())
    return outcome


def stop_team(options: RunOptions, out: Path, team: Team, runner: Runner, course: Course) -> None:
    """Stop every process in order, signals deferred: beside external robots the agents, the
    recorder, then a zero command to every robot; else the simulator's process first (no odometry
    more; together with the agents' when a process died), then the agents', the recorder's last
    (it drains). A signal that arrives meanwhile in a
    run that had ended otherwise gives its exit code, but the result stands."""
    children, simulator, recorder = team.children, team.simulator, team.recorder
    with signals_deferred("run: already stopping the nodes and finalizing the bag") as arrived:
        if options.external_robots:
            external.stop_external(children, recorder, runner.link)
        close_ros(runner.executor, runner.node, runner.context)
        others = [c for c in children if c not in (simulator, recorder)]
        if simulator is not None and course.outcome.ending is Ending.DIED:
            # a dead reader holds every writer's wait for acknowledgements to its deadline: the
            # run failed, so the simulator and the agents wait out theirs together, not in turn
            others = [simulator, *others]
        elif simulator is not None:
            running = simulator.process.poll() is None
            stop([simulator], grace=simulator.stop_grace())
            if running:  # the agents answer its last odometry (it had not finished on its own)
                time.sleep(0.3)
        # the recorder, stopped last, drains until its topics are quiet (cmas_common.runner.drain)
        stop(others, grace=max((c.stop_grace() for c in others), default=0.0))
        if (
            options.multihost is not None and "start" in course.mission
        ):  # every host's agents stopped: then the recorder
            course.remote_errors = hosts.collect_statistics(options.multihost, options.domain_id, out / "stats")
        if recorder is not None:
            stop([recorder], grace=recorder.stop_grace())  # it drains up to 30 s
    if arrived and course.interrupted is None:
        course.interrupted = interrupt_for(arrived[0])
        course.signal_during_close = signal.Signals(arrived[0]).name


def mission_ended(simulator: Child | None, outcome: Outcome) -> bool:
    """Whether the mission had ended when a signal arrived: the runner saw it complete, or the
    simulator had already finished it and exited cleanly (the runner had not looked yet)."""
    if outcome.complete:
        return True
    return simulator is not None and simulator.process.poll() == 0


def layout_text(layout: str, children: list[Child]) -> str:
    """``"layout grouped: recorder, simulator, agents-1 (3 nodes), ..."``: the processes of a
    layout that groups nodes; just the layout's name for per-robot."""
    if layout == "per-robot":
        return "layout per-robot"
    return f"layout {layout}: " + ", ".join(
        c.name + (f" ({len(c.nodes)} nodes)" if len(c.nodes) > 1 else "") for c in children
    )
