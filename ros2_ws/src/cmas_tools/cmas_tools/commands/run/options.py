"""What ``cmas run`` is asked: :class:`RunOptions`, the arguments that say it, and the layout
they say together."""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from cmas_sim.backends import SIMULATORS
from cmas_tools.analysis.run_status import Required
from cmas_tools.launch import domains
from cmas_tools.launch.processes import LAYOUTS
from cmas_tools.scenario import DEFAULT_SCENARIO, Scenario, ScenarioError
from cmas_tools.usage import ArgumentParser, UsageError, gain_file, positive_seconds

if TYPE_CHECKING:
    from cmas_tools.launch.hosts import HostsRun


@dataclass(frozen=True)
class RunOptions:
    """What ``cmas run`` was asked, each value settled once: built by
    :func:`cmas_tools.commands.run.parse_args` from the parsed arguments (the layout ``--layout``,
    ``--one-process`` and ``--processes`` say together, the grouped placement, the domain and where
    it came from); a value settled later is a new options object (:func:`dataclasses.replace`): the
    hosts file's domain and this machine's part of it (:func:`cmas_tools.launch.hosts.configure`),
    the leased domain (:func:`cmas_tools.launch.domains.lease_domain`), the grouped layout's process
    count and the mission's duration (:func:`cmas_tools.commands.run.prepare.prepare`)."""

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
    require_safety: bool
    allow_degraded: bool
    external_robots: bool
    foxglove: bool
    foxglove_host: str
    foxglove_port: int
    hosts: str | None
    host: str | None
    duration: float | None  #: --duration; once prepared, the mission's (scenario.check_duration)
    multihost: HostsRun | None = None  #: with --hosts: this machine's part
    simulator: str | None = None  #: --simulator; None: the scenario's

    @property
    def required(self) -> Required:
        """What the run must hold beyond running right (``--require-pace``, ``--require-safety``)."""
        return Required(pace=self.require_pace, safety=self.require_safety)

    @property
    def domain_id(self) -> int:
        return self.domain.domain_id

    @property
    def mission_duration(self) -> float:
        """The mission's duration, as :func:`cmas_tools.commands.run.prepare.prepare` resolved it."""
        assert self.duration is not None, "resolved by prepare"
        return self.duration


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
    parser.add_argument(
        "--simulator",
        choices=SIMULATORS,
        help="what moves the robots (default: the scenario's simulator:, else kinematic): kinematic ideal unicycles; "
        "mujoco TurtleBot3 Burger-like robots with physics, odom from their wheel encoders and the true pose on "
        "/<robot>/ground_truth",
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
        "--require-safety",
        action="store_true",
        help="a run with a collision, or with the safety filter on a closest pair nearer than its limit, is "
        "degraded, exit 2 (real robots, safety studies); by default it is reported only (the summary's "
        "safety line)",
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
            (f"--simulator {args.simulator}", args.simulator is not None),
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
