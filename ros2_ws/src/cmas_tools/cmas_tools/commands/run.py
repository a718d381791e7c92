"""``cmas run``: a scenario as ROS 2 nodes, one process per robot (or, with ``--layout
one-process``, all in one; with ``--processes K``, the agents in K), recorded to MCAP.

Everything is checked before anything is spawned (scenario, gain file, output folder, layout).
Then: recorder, simulator, leader and followers start on one ROS domain, as separate processes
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
Ctrl-C (or SIGTERM, SIGHUP) still leaves a finalized bag. The bag folder gets ``metrics.json``
with the run's ``status`` (complete, degraded, interrupted, contaminated, failed), ``health``
counts (:mod:`cmas_tools.analysis.run_status`) and ``runtime`` (with ``layout``, ``processes``,
``agent_processes``, ``nodes_by_process``); the summary printed starts with the status, then the
layout. A disk that fills during the run ends it ``failed`` with one line saying so and what it
left (the bag cut short, which readers refuse as truncated); every file the runner writes is
whole or absent.

Exit codes (:mod:`cmas_tools.usage`): 0 the run completed, or recovered from the faults it was
told to recover from (or, with ``--allow-degraded``, was degraded); 1 bad input (argument,
scenario, gain file, output folder), nothing spawned; 2 the run was degraded (its result may not
be the nominal one: commands missing, a watchdog's stop, messages lost; with ``--require-pace``, the
pace asked not held), contaminated or failed (a node died, discovery incomplete, no metrics from
the bag); 130, 143, 129 interrupted by SIGINT, SIGTERM, SIGHUP (bag finalized, ``metrics.json``
written with ``status: interrupted``). The pace a run reached (real-time factor, late steps, worst
lag) is always reported and, unless ``--require-pace``, judges nothing: in lockstep a run behind
real time computes the same result. A signal that arrives once the mission has ended, while the
nodes stop and the bag is finalized, keeps the run's status (the summary says the close was
hurried) and gives the signal's exit code.
"""

from __future__ import annotations

import argparse
import errno
import hashlib
import math
import os
import resource
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from cmas_common.atomic import (
    OutputError,
    check_writable_file,
    copy_file_atomic,
    out_of_space,
    write_text_atomic,
)
from cmas_leader.controllers import make_controller
from cmas_leader.synthesis import ConfigError, load_config
from cmas_msgs.msg import AgentState
from cmas_tools.analysis.run_metrics import write_run_metrics, write_unmeasured_run
from cmas_tools.analysis.run_status import exit_code, status_lines
from cmas_tools.bag.reader import BagError, open_bag
from cmas_tools.launch import dds_profile, domains, external, hosts, middleware
from cmas_tools.launch.hosts import HostsRun
from cmas_tools.launch.limits import ProcessLimitError, check_process_limit
from cmas_tools.launch.parameters import expected_graph, node_parameters
from cmas_tools.launch.processes import (
    COMPLETE,
    GROUPED_PLACEMENT,
    INTERRUPTED,
    LAYOUTS,
    PLACEMENTS,
    RECORDER,
    SIMULATOR,
    Child,
    CpuMeter,
    Ending,
    Faults,
    Outcome,
    RunError,
    close_ros,
    death_notice,
    plan_processes,
    spawn,
    spawn_plan,
    stop,
    teardown_timed_out,
)
from cmas_tools.launch.supervision import PublisherWatch, start_simulation, supervise, wait_for_graph
from cmas_tools.live.foxglove_bridge import bridge_parameters, spawn_bridge
from cmas_tools.live.options import add_foxglove_arguments, check_foxglove_arguments
from cmas_tools.scenario import DEFAULT_SCENARIO, Scenario, ScenarioError, load_scenario
from cmas_tools.signals import interrupt_for, interrupt_name, signals_deferred
from cmas_tools.usage import (
    EXIT_NEGATIVE,
    EXIT_OK,
    ArgumentParser,
    UsageError,
    gain_file,
    in_option_terms,
    interrupt_exit_code,
    positive_seconds,
    run_subcommand,
)


@dataclass(frozen=True)
class RunOptions:
    """What ``cmas run`` was asked, each value settled once: built by :func:`parse_args` from the
    parsed arguments (the layout ``--layout``, ``--one-process`` and ``--processes`` say together,
    the grouped placement, the domain and where it came from); a value settled later is a new
    options object (:func:`dataclasses.replace`): the hosts file's domain and this machine's part of
    it (:func:`cmas_tools.launch.hosts.configure`), the leased domain
    (:func:`cmas_tools.launch.domains.lease_domain`), the grouped layout's process count and the
    mission's duration (:func:`prepare`)."""

    scenario: str
    out: str | None
    gains: Path | None
    controller: str | None
    allow_uncertified: bool
    allow_clipping: bool
    speed: float
    domain: domains.Domain
    layout: str
    processes: int | None  #: --processes; once prepared, the grouped layout's agent processes (else None)
    placement: str
    no_viz: bool
    progress: str
    startup_timeout: float
    respawn: bool
    require_pace: bool
    allow_degraded: bool
    external_robots: bool
    foxglove: bool
    foxglove_host: str
    foxglove_port: int
    hosts: str | None
    host: str | None
    duration: float | None  #: --duration; once prepared, the mission's (scenario.check_duration)
    multihost: HostsRun | None = None  #: with --hosts: this machine's part

    @property
    def domain_id(self) -> int:
        return self.domain.domain_id

    @property
    def mission_duration(self) -> float:
        """The mission's duration, as :func:`prepare` resolved it."""
        assert self.duration is not None, "resolved by prepare"
        return self.duration


def parse_args(argv) -> RunOptions:
    parser = ArgumentParser(prog="cmas run", description=__doc__.split("\n\n")[0])
    add_mission_arguments(parser)
    add_process_arguments(parser)
    add_foxglove_arguments(parser)  # the live view (cmas_tools.live)
    args = parser.parse_args(argv)
    check_external_robots(args)
    check_foxglove_arguments(args)
    if args.host is not None and args.hosts is None:
        raise UsageError("--host: names a host of a hosts file: give --hosts FILE too")
    if not (args.speed >= 0 and math.isfinite(args.speed)):
        raise UsageError(f"--speed: expected a finite number >= 0 (0: as fast as the nodes answer), got {args.speed:g}")
    layout = resolve_layout(args.layout, args.one_process, args.processes)
    if args.respawn and layout != "per-robot":
        raise UsageError(
            f"--respawn: restarts an agent's own process (layout per-robot); in the {layout} layout a process "
            "holds several nodes: use --layout per-robot"
        )
    placement = os.environ.get("CMAS_GROUPED_PLACEMENT") or GROUPED_PLACEMENT
    if placement not in PLACEMENTS:
        raise UsageError(f"CMAS_GROUPED_PLACEMENT: expected one of {', '.join(PLACEMENTS)}, got {placement!r}")
    return RunOptions(
        scenario=args.scenario,
        out=args.out,
        gains=args.gains,
        controller=args.controller,
        allow_uncertified=args.allow_uncertified,
        allow_clipping=args.allow_clipping,
        speed=args.speed,
        domain=domains.Domain.of_args(args),
        layout=layout,
        processes=args.processes,
        placement=placement,
        no_viz=args.no_viz,
        progress=args.progress,
        startup_timeout=args.startup_timeout,
        respawn=args.respawn,
        require_pace=args.require_pace,
        allow_degraded=args.allow_degraded,
        external_robots=args.external_robots,
        foxglove=args.foxglove,
        foxglove_host=args.foxglove_host,
        foxglove_port=args.foxglove_port,
        hosts=args.hosts,
        host=args.host,
        duration=args.duration,
    )


def add_mission_arguments(parser: ArgumentParser) -> None:
    """What the mission is: scenario, duration, output, gains, controller, speed, domain."""
    parser.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        help=f"scenario YAML, or the name of a shipped one (default: {DEFAULT_SCENARIO})",
    )
    parser.add_argument("--duration", type=positive_seconds, help="simulated seconds (default: the scenario's)")
    parser.add_argument("--out", help="bag folder to create (default: runs/<scenario>-<date>)")
    parser.add_argument(
        "--gains", type=gain_file, help="gain file (or package://...) for the convex leader (default: the scenario's)"
    )
    parser.add_argument(
        "--controller", choices=("convex", "kanayama"), help="override the scenario's leader controller"
    )
    parser.add_argument(
        "--allow-uncertified",
        action="store_true",
        help="accept a gain file marked uncertified (the paper's Appendix gains)",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="simulated seconds per wall second; 0 = as fast as the nodes answer (default 1)",
    )
    parser.add_domain_id_argument("of the run")


def add_process_arguments(parser: ArgumentParser) -> None:
    """How the run is held: layout, viz, progress, discovery, restarts, judging, hosts, robots."""
    parser.add_argument(
        "--layout",
        choices=LAYOUTS,
        help="which node runs in which process (the same nodes, topics and parameters in each): per-robot "
        "(default) a process per node; one-process the recorder, the simulator and every agent as nodes of "
        "one process (composition: less CPU, figures in docs/benchmarks.md); grouped the agents in K "
        "processes (--processes K; default the usable cores), the simulator and the recorder in the first",
    )
    parser.add_argument("--one-process", action="store_true", help="the same as --layout one-process")
    parser.add_argument(
        "--processes",
        type=process_count,
        metavar="K",
        help="spread the agents over K processes in contiguous blocks (the grouped layout; K at most the "
        "scenario's agents), the simulator and the recorder in the first",
    )
    parser.add_argument(
        "--no-viz",
        action="store_true",
        help="do not start the viz node (/<robot>/path, /cmas/markers for RViz/Foxglove)",
    )
    parser.add_argument(
        "--progress",
        choices=("auto", "on", "off"),
        default="auto",
        help="progress bar (auto: when stdout is a terminal)",
    )
    parser.add_argument(
        "--startup-timeout", type=positive_seconds, default=60.0, help="wall seconds allowed for discovery (default 60)"
    )
    parser.add_argument(
        "--allow-clipping",
        action="store_true",
        help="accept a gain file whose scheduling box does not cover what the reference needs (zeta clipped)",
    )
    parser.add_argument(
        "--respawn",
        action="store_true",
        help="restart an agent process that dies (layout per-robot; a follower from the speed it last published), "
        "instead of ending the run failed; the time to rejoin consensus goes into metrics.json (faults)",
    )
    parser.add_argument(
        "--require-pace",
        action="store_true",
        help="with --speed K > 0: a run that does not hold the pace asked (more than 1%% of its control steps "
        "late) is degraded, exit 2 (a real-time capacity benchmark, real robots); by default the pace is "
        "reported only",
    )
    parser.add_argument(
        "--allow-degraded",
        action="store_true",
        help="exit 0 (with a warning) for a run whose status is degraded; metrics.json still says degraded",
    )
    parser.add_argument(
        "--hosts",
        metavar="FILE",
        help="a run over several machines: the hosts file saying which host runs the simulator and the recorder "
        "(and keeps the run) and which robots each other runs; the same command on every host, each starting its "
        "own nodes (docs/multihost.md)",
    )
    parser.add_argument(
        "--host", metavar="NAME", help="with --hosts: which host this machine is (default: the one with its address)"
    )
    parser.add_argument(
        "--external-robots",
        action="store_true",
        help="beside an external simulator (Gazebo) or real robots: no cmas simulator, no /clock; the leader, the "
        "followers and the recorder on wall-clock time, started once every robot's odometry flows, each robot left "
        "with a zero command at the end (the scenario's external: section names the robots' topics and odometry "
        "frames; docs/real-robots.md)",
    )


def check_external_robots(args) -> None:
    """``--external-robots`` goes with a process per node, the robots' own time and no restarts."""
    if not args.external_robots:
        return
    given = [
        option
        for option, used in (
            ("--hosts", args.hosts is not None),
            ("--respawn", args.respawn),
            ("--one-process", args.one_process),
            ("--processes", args.processes is not None),
            (f"--layout {args.layout}", args.layout not in (None, "per-robot")),
            (f"--speed {args.speed:g}", args.speed != 1.0),
        )
        if used
    ]
    if given:
        raise UsageError(
            f"--external-robots: runs on the robots' wall-clock time with a process per node; it does not go with "
            f"{', '.join(given)}"
        )


def process_count(text: str) -> int:
    """The argparse type of ``--processes``: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of processes >= 1, got {text}")
    return value


def resolve_layout(layout: str | None, one_process: bool, processes: int | None) -> str:
    """The layout ``--layout``, ``--one-process`` and ``--processes`` say together (per-robot if
    none does); a contradiction is a :class:`UsageError`."""
    if one_process:
        if layout not in (None, "one-process"):
            raise UsageError(f"--one-process: is --layout one-process; it contradicts --layout {layout}")
        layout = "one-process"
    if processes is not None:
        if layout not in (None, "grouped"):
            given = "--one-process" if one_process else f"--layout {layout}"
            raise UsageError(
                f"--processes: spreads the agents over K processes (the grouped layout); it contradicts {given}"
            )
        layout = "grouped"
    return layout or "per-robot"


def agent_processes(args, scenario: Scenario) -> int | None:
    """How many processes hold the agents in the grouped layout (None in the others):
    ``--processes``, at most the scenario's agents (a larger K is a usage error, naming both), or,
    not given, the cores this process may use, clamped to the agents."""
    if args.layout != "grouped":
        return None
    agents = len(scenario.robot_ids)
    if args.processes is None:
        return max(1, min(len(os.sched_getaffinity(0)), agents))
    if args.processes > agents:
        raise ScenarioError(
            f"--processes: expected at most {agents} (the agents of {scenario.name}: the leader and "
            f"{agents - 1} follower{'s' if agents != 2 else ''}), got {args.processes}"
        )
    return args.processes


# -- checks before anything is spawned --------------------------------------------------------
def prepare(options: RunOptions) -> tuple[Scenario, RunOptions, Path, Path | None]:
    """Validate everything; return (scenario, the options with the mission's duration and the
    grouped layout's process count resolved, output folder, gain file or None)."""
    scenario = load_scenario(options.scenario)
    duration = scenario.check_duration(options.duration)
    if options.multihost is not None:
        options.multihost.hosts.robots(scenario)  # every robot on exactly one host
    options = replace(options, duration=duration, processes=agent_processes(options, scenario))
    check_processes_fit(options, scenario)
    gains = check_leader(scenario, options)
    out = new_output_folder(options.out, f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    return scenario, options, out, gains


def check_leader(scenario: Scenario, options: RunOptions) -> Path | None:
    """The scenario's scheduled kills fit the run, and the convex leader's gain file (given, the
    scenario's, or synthesized) loads for the mission; return that gain file (None: kanayama)."""
    duration = options.mission_duration
    for k, fault in enumerate(scenario.faults):
        if fault.kind != "kill":
            continue
        if not options.respawn:
            raise ScenarioError(
                f"{scenario.path}: faults[{k}]: {fault.describe()}: a scheduled kill needs --respawn (a dead agent "
                "otherwise ends the run failed)"
            )
        if fault.at >= duration:
            raise ScenarioError(
                f"{scenario.path}: faults[{k}]: {fault.describe()}: expected a time inside --duration {duration:g} s"
            )
    controller = options.controller or scenario.leader.controller
    gains: Path | None = None
    if controller == "convex":
        gains = options.gains or scenario.leader.gains
        if gains is None or not gains.exists():
            if scenario.leader.synthesis is None:
                missing = f"no such gain file: {gains}" if gains is not None else "none given for the convex controller"
                raise ScenarioError(
                    f"{scenario.path}: leader.gains: {missing} (and no leader.synthesis config to make "
                    "it from; or pass --gains)"
                )
            gains = synthesize_cached(scenario.leader.synthesis)

        try:
            make_controller(
                "convex",
                str(gains),
                options.allow_uncertified or scenario.leader.allow_uncertified,
                reference=scenario.trajectory(),
                duration=duration,
                allow_clipping=options.allow_clipping,
            )
        except ValueError as exc:  # the gain file's own errors name it already
            message = in_option_terms(str(exc))
            raise ScenarioError(message if str(gains) in message else f"{gains}: {message}") from None
    return gains


def check_processes_fit(options: RunOptions, scenario: Scenario) -> None:
    """The run's node processes (its layout's, the viz node's, the live view's) fit under the
    user's process limit (:func:`cmas_tools.launch.limits.check_process_limit`), else a
    :class:`ScenarioError` before anything is spawned."""
    plans = plan_processes(scenario, options.layout, options.processes, options.placement)
    count = len(plans) + (0 if options.no_viz else 1) + (1 if options.foxglove else 0)
    try:
        check_process_limit(count, options.layout)
    except ProcessLimitError as exc:
        raise ScenarioError(f"{scenario.path}: {len(scenario.robot_ids)} robots: {exc}") from None


def new_output_folder(given: str | None, default_name: str) -> Path:
    """The ``--out`` folder (``runs/<default_name>`` under the working directory if not given),
    created empty and writable: an existing non-empty folder is refused, never mixed into
    (``ScenarioError`` naming --out)."""
    runs = Path.cwd() / "runs"
    out = (Path(given) if given else runs / default_name).resolve()
    if not given and out.parent != runs.resolve():  # a scenario name is a plain name: this cannot happen
        raise ScenarioError(f"name: {default_name!r} would place the run outside {runs}")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ScenarioError(f"--out: {out} exists and is not an empty folder (choose a new one)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ScenarioError(f"--out: cannot write to {out}: {exc.strerror}") from None
    return out


def synthesize_cached(config: Path | None) -> Path:
    """The gain file synthesized from ``config``, cached by content in the user's cache folder
    (``$XDG_CACHE_HOME/cmas/gains``, by default ``~/.cache/cmas/gains``)."""

    if config is None or not config.exists():
        raise ScenarioError(f"leader.synthesis: no synthesis config to make the missing gain file from ({config})")
    try:
        load_config(config)  # a bad config is named before anything is announced or solved
    except ConfigError as exc:
        raise ScenarioError(f"leader.synthesis: {exc}") from None
    digest = hashlib.sha256(config.read_bytes()).hexdigest()[:16]
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "cmas" / "gains"
    cached = cache / f"{config.stem}-{digest}.json"
    if not cached.exists():
        try:
            check_writable_file(cached)
            cached.parent.mkdir(parents=True, exist_ok=True)
        except (OutputError, OSError) as exc:
            raise ScenarioError(
                f"leader.synthesis: cannot cache the gains synthesized from {config.name} "
                f"({exc.strerror if isinstance(exc, OSError) else exc}); set XDG_CACHE_HOME or pass --gains"
            ) from None
        print(f"run: synthesizing gains from {config} (cached in {cached})", file=sys.stderr)
        from cmas_tools.commands.synth import command as synth  # noqa: PLC0415 (CVXPY, only to synthesize)

        if synth(["--config", str(config), "--out", str(cached)]) != 0:
            raise ScenarioError(f"leader.synthesis: synthesis from {config} failed (see above)")
    return cached


# -- the run ----------------------------------------------------------------------------------
def command(argv: list[str]) -> int:
    """``cmas run`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""
    options = parse_args(argv)
    if options.hosts is not None:  # the domain, ROS_STATIC_PEERS: before all
        multihost, domain = hosts.configure(
            options.hosts, options.host, options.domain, options.layout, options.respawn
        )
        options = replace(options, multihost=multihost, domain=domain)
    # first: a run refused for its domain has made nothing yet
    output = options.out or str(Path.cwd() / "runs")
    lease, domain = domains.lease_domain(options.domain, f"cmas run {options.scenario}", output)
    options = replace(options, domain=domain)
    try:
        try:
            scenario, options, out, gains = prepare(options)
        except ScenarioError as exc:
            raise UsageError(str(exc)) from None
        if lease is not None:
            lease.note(f"cmas run {scenario.name}", str(out))
        return execute(scenario, options, out, gains)
    except RunError as exc:  # the run failed: the message may quote a log, on several lines
        print(f"cmas run: error: {exc}", file=sys.stderr)
        return EXIT_NEGATIVE
    finally:
        if lease is not None:
            lease.release()


def main(argv: list[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("run", command, argv)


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
    )
    course.mission["end"] = (time.monotonic(), meter.read(), meter.by_child())
    return outcome


def stop_team(options: RunOptions, out: Path, team: Team, runner: Runner, course: Course) -> None:
    """Stop every process in order, signals deferred: beside external robots the agents, the
    recorder, then a zero command to every robot; else the simulator's process first (no odometry
    more), then the agents', the recorder's last (it drains). A signal that arrives meanwhile in a
    run that had ended otherwise gives its exit code, but the result stands."""
    children, simulator, recorder = team.children, team.simulator, team.recorder
    with signals_deferred("run: already stopping the nodes and finalizing the bag") as arrived:
        if options.external_robots:
            external.stop_external(children, recorder, runner.link)
        close_ros(runner.executor, runner.node, runner.context)
        if simulator is not None:
            stop([simulator], grace=simulator.stop_grace())
            time.sleep(0.3)
        others = [c for c in children if c not in (simulator, recorder)]
        stop(others, grace=max((c.stop_grace() for c in others), default=0.0))
        time.sleep(0.3)
        if (
            options.multihost is not None and "start" in course.mission
        ):  # every host's agents stopped: then the recorder
            course.remote_errors = hosts.collect_statistics(options.multihost, options.domain_id, out / "stats")
        if recorder is not None:
            stop([recorder], grace=recorder.stop_grace())  # it drains up to 30 s
    if arrived and course.interrupted is None:
        course.interrupted = interrupt_for(arrived[0])
        course.signal_during_close = signal.Signals(arrived[0]).name


def account(
    scenario: Scenario,
    options: RunOptions,
    files: RunFiles,
    gains: Path | None,
    team: Team,
    runner: Runner,
    course: Course,
) -> int:
    """What the run leaves and says: the mission's record beside external robots, the run's
    description in the bag, its status and figures in ``metrics.json``, the summary, the exit
    code."""
    out = files.out
    if options.external_robots:  # the mission's record, in the simulator's place
        (out / "stats").mkdir(exist_ok=True)
        external.write_mission_record(
            out / "stats" / "simulator.json",
            course.outcome,
            course.mission_start,
            time.time(),
            options.mission_duration,
        )
    runtime = runtime_record(scenario, options, files, team, course)
    bag = out / "bag"
    own_errors: list[OSError] = []  # what this process could not write
    if bag.is_dir():
        try:
            keep_run_description(bag, scenario, files.params_file, gains)
        except OSError as exc:
            own_errors.append(exc)
    full = disk_full(out, team.children, own_errors)
    for failure in own_errors if not full else ():
        print(
            f"cmas run: error: cannot keep the run's description in {bag / 'run'}: {failure.strerror}",
            file=sys.stderr,
        )
    for c in team.children:
        if teardown_timed_out(c):
            print(
                f"run: warning: {c.name}: its teardown hung after its data was flushed (rclpy; see {c.log}); "
                f"it ended itself",
                file=sys.stderr,
            )
    outcome, errors = settle_outcome(team, course, full)
    faults = runner.faults.records if runner.faults is not None else None
    metrics = measure(bag, out, scenario, runtime, outcome, faults, options, quiet=bool(errors or full), full=full)
    status = metrics["status"] if metrics is not None else "failed" if outcome == "complete" else outcome
    if full and status != "interrupted":
        status = "failed"
    if metrics is not None:
        print_summary(metrics, bag)
    if full:
        print(f"cmas run: error: {full}", file=sys.stderr)
    return verdict(status, options, course)


def runtime_record(scenario: Scenario, options: RunOptions, files: RunFiles, team: Team, course: Course) -> dict:
    """``metrics.json``'s ``runtime``: wall time and the nodes' CPU, the layout and its processes,
    the restarts, the hosts, a signal during the close, and the mission's own wall time and CPU."""
    children = team.children
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.monotonic() - course.wall_start
    runtime = {
        "wall_s": wall,
        "nodes_cpu_s": usage.ru_utime + usage.ru_stime,
        "speed": options.speed,
        "executor": files.env.get("CMAS_EXECUTOR", "events"),
        "layout": options.layout,
        **({"placement": options.placement} if options.layout == "grouped" else {}),  # of the simulator and recorder
        "processes": sum(1 for c in children if not c.replaced),  # the viz node's included, restarts not
        **({"respawn": True, "restarts": sum(1 for c in children if c.replaced)} if options.respawn else {}),
        "agent_processes": sum(
            1 for c in children if any(n.endswith("/controller") for n in c.nodes) and not c.replaced
        ),
        "nodes_by_process": {c.name: list(c.nodes) for c in children if not c.replaced},
        **({"hosts": options.multihost.hosts.nodes(scenario)} if options.multihost is not None else {}),
        "nodes_cpu_percent_of_one_core": 100.0 * (usage.ru_utime + usage.ru_stime) / max(wall, 1e-9),
        **({"signal_during_close": course.signal_during_close} if course.signal_during_close else {}),
    }
    mission = course.mission
    if "end" in mission:  # the mission alone: no imports, no discovery, no shutdown
        (t0, cpu0, each0), (t1, cpu1, each1) = mission["start"], mission["end"]
        runtime["mission_wall_s"] = t1 - t0
        runtime["mission_cpu_percent_of_one_core"] = 100.0 * (cpu1 - cpu0) / max(t1 - t0, 1e-9)
        runtime["mission_cpu_percent_by_process"] = {
            name: 100.0 * (seconds - each0.get(name, 0.0)) / max(t1 - t0, 1e-9) for name, seconds in each1.items()
        }
    return runtime


def settle_outcome(team: Team, course: Course, full: str | None) -> tuple[str, list[str]]:
    """The run's status as the runner knows it (complete, interrupted, contaminated, failed) and
    its errors: the outcome's message, every process that failed while stopping, the other hosts'
    failures (each makes a complete run failed). A full disk makes any run but an interrupted one
    failed, and is said once, last; else the errors are printed here."""
    outcome = course.outcome
    status = outcome.status
    errors = [] if outcome.ending in (Ending.COMPLETE, Ending.INTERRUPTED) else [outcome.message]
    failed = [
        c
        for c in team.children
        if c.process.returncode not in (0, -signal.SIGINT) and not teardown_timed_out(c) and not c.replaced
    ]
    for c in failed:
        errors.append(death_notice(c, "while stopping"))
        status = "failed" if status == "complete" else status
    for error in course.remote_errors:  # another host's nodes failed, or it gave no statistics
        errors.append(error)
        status = "failed" if status == "complete" else status
    if full:  # the cause of every failure: said once, last
        status = "interrupted" if status == "interrupted" else "failed"
    else:
        for error in errors:
            print(f"cmas run: error: {error}", file=sys.stderr)
    return status, errors


def measure(
    bag: Path,
    out: Path,
    scenario: Scenario,
    runtime: dict,
    outcome: str,
    faults: list | None,
    options: RunOptions,
    quiet: bool,
    full: str | None,
) -> dict | None:
    """``metrics.json`` from the bag; without figures, the status and the nodes' counts still
    (None if not even those could be written). ``quiet``: the errors said already explain a bag
    without figures."""
    try:
        return write_run_metrics(
            bag, out / "stats", scenario, runtime, outcome, faults=faults, require_pace=options.require_pace
        )
    except (BagError, ValueError, OSError) as exc:
        if not quiet:
            print(f"cmas run: error: no metrics for this run: {exc}", file=sys.stderr)
        try:
            if bag.is_dir():
                return write_unmeasured_run(
                    bag, out / "stats", outcome, str(exc), scenario, runtime, require_pace=options.require_pace
                )
        except (ValueError, OSError) as again:  # unreadable statistics: the line above says the rest
            if not full:
                print(f"cmas run: error: no status written: {again}", file=sys.stderr)
    return None


def verdict(status: str, options: RunOptions, course: Course) -> int:
    """The exit code of a run of ``status``: a signal's own (also one that arrived during the
    close of a run that had ended, whose result stands), else by the status."""
    interrupted, signal_during_close = course.interrupted, course.signal_during_close
    code = exit_code(status, options.allow_degraded, interrupt_exit_code(interrupted) if interrupted else None)
    if signal_during_close is not None and interrupted is not None:
        print(
            f"run: {signal_during_close} arrived after the mission's end, while the nodes stopped and the bag was "
            f"finalized: the close was hurried along, the result stands ({status}); exit "
            f"{interrupt_exit_code(interrupted)} for the signal",
            file=sys.stderr,
        )
        code = interrupt_exit_code(interrupted)
    if status == "degraded" and code == EXIT_OK:
        print("run: warning: the run is degraded (see the status above); accepted by --allow-degraded", file=sys.stderr)
    return code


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


def keep_run_description(bag: Path, scenario: Scenario, params_file: Path, gains: Path | None) -> None:
    """Copy what made the run into ``<bag>/run/`` (the nodes' parameters, the scenario, the gain
    file), so replay and report need nothing but the bag folder."""

    folder = bag / "run"
    folder.mkdir(exist_ok=True)
    copy_file_atomic(params_file, folder / "params.yaml")  # whole or absent, also on a full disk
    copy_file_atomic(scenario.path, folder / "scenario.yaml")
    if gains is not None:
        copy_file_atomic(gains, folder / "gains.json")


NO_SPACE = os.strerror(errno.ENOSPC)  # "No space left on device", as a node's log quotes it


def disk_full(out: Path, children: list[Child], own_errors: list[OSError]) -> str | None:
    """The one line for a run that ran out of disk space (this process's writes, or a node's log
    says so), saying what that left; None if it did not."""
    in_logs = [c.name for c in children if _log_mentions(c.log, NO_SPACE)]
    if not in_logs and not any(out_of_space(exc) for exc in own_errors):
        return None
    who = f" ({', '.join(in_logs)} could not write)" if in_logs else ""
    bag = out / "bag"
    try:
        complete = (bag / "metadata.yaml").is_file() and open_bag(bag) is not None
    except BagError:
        complete = False
    if complete:
        left = f"{bag} is complete, but not every file of the run folder could be written"
    else:
        left = (
            f"{bag} is incomplete (cut short where the disk filled: cmas report refuses it; "
            f"cmas bag reindex {bag} recovers what reached the disk once there is space)"
        )
    free = shutil.disk_usage(out).free if out.exists() else 0
    return f"no space left on the device of {out} ({free} bytes free){who}: the run failed; {left}"


def _log_mentions(log: Path, text: str) -> bool:
    try:
        return text in log.read_text(errors="replace")
    except OSError:
        return False


def print_summary(metrics: dict, bag: Path) -> None:
    """The status line first (and its counts unless complete), then the run's figures."""
    for line in status_lines(metrics["status"], metrics["health"]):
        print(f"run: {line}")
    runtime = metrics.get("runtime", {})
    if "layout" in runtime:
        count = runtime["processes"]
        print(
            f"run: layout {runtime['layout']}: {count} process{'es' if count != 1 else ''}, "
            f"{runtime['agent_processes']} holding agents"
        )
    if "leader" not in metrics:
        print(f"run: no figures ({metrics.get('error', 'the bag gives none')}); status in {bag / 'metrics.json'}")
        return
    leader = metrics["leader"]
    print(
        f"run: leader RMS error x {leader['rms_x']:.4f} m, y {leader['rms_y']:.4f} m "
        f"(paper: 0.0145 m, 0.0261 m; second half {leader.get('rms_x_second_half', float('nan')):.4f} m, "
        f"{leader.get('rms_y_second_half', float('nan')):.4f} m)"
    )
    for fid, f in metrics["followers"].items():
        print(
            f"run: {fid}: final speed error {f['final_speed_error']:+.4f} m/s, heading error {f['final_heading_error']:+.4f} rad"
        )
    check = metrics.get("recording", {})
    if check:
        print(
            f"run: recorded {check.get('messages', 0)} messages; lost: {check.get('lost', {}) or 'none'}"
            + (f"; recorded but not sent: {check['unsent']}" if check.get("unsent") else "")
            + (
                f"; from processes that died (their counts died with them): {check['recorded_before_restart']}"
                if check.get("recorded_before_restart")
                else ""
            )
        )
    for fault in metrics.get("faults", []):
        rejoined = (
            f"rejoined consensus at t={fault['rejoined_at']:.2f} s, {fault['time_to_rejoin']:.2f} s after its death"
            if fault.get("rejoined_at") is not None
            else "did not rejoin consensus (|v - v_leader| >= 0.01 m/s to the end)"
        )
        back = (
            f"back at t={fault['back_at']:.2f} s (its successor's first state, {fault['missing_steps']} control "
            "step(s) without it), "
            if fault.get("back_at") is not None
            else ""
        )
        print(f"run: fault: {fault['node']} died at t={fault['died_at']:.2f} s (its last state), {back}{rejoined}")
    print(f"run: bag {bag}  (metrics: {bag / 'metrics.json'})")


if __name__ == "__main__":
    sys.exit(main())
