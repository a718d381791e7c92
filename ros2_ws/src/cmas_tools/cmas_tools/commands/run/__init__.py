"""``cmas run``: a scenario as ROS 2 nodes, one process per robot (or, with ``--layout
one-process``, all in one; with ``--processes K``, the agents in K), recorded to MCAP.

Everything is checked before anything is spawned (scenario, gain file, layout:
:mod:`cmas_tools.commands.run.prepare`; the output folder: :func:`new_output_folder`), over one
typed options object (:class:`cmas_tools.commands.run.options.RunOptions`). Then the run's phases
(:mod:`cmas_tools.commands.run.phases`, with the runner's own ROS node: imported only once the
input is accepted) and what the run leaves and says (:mod:`cmas_tools.commands.run.accounting`).

Exit codes (:mod:`cmas_tools.usage`): 0 the run completed, or recovered from the faults it was
told to recover from (or, with ``--allow-degraded``, was degraded); 1 bad input (argument,
scenario, gain file, output folder), nothing spawned; 2 the run was degraded (its result may not
be the nominal one: commands missing, a watchdog's stop, messages lost; with ``--require-pace``, the
pace asked not held), stopped (the team-wide stop, ``/cmas/stop``), contaminated or failed (a
node died, discovery incomplete, no metrics from the bag); 130, 143, 129 interrupted by SIGINT, SIGTERM, SIGHUP (bag finalized, ``metrics.json``
written with ``status: interrupted``). The pace a run reached (real-time factor, late steps, worst
lag) is always reported and, unless ``--require-pace``, judges nothing: in lockstep a run behind
real time computes the same result. A signal that arrives once the mission has ended, while the
nodes stop and the bag is finalized, keeps the run's status (the summary says the close was
hurried) and gives the signal's exit code.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from cmas_tools.commands.run.options import (
    RunOptions,
    add_mission_arguments,
    add_process_arguments,
    check_external_robots,
    resolve_layout,
)
from cmas_tools.commands.run.prepare import prepare
from cmas_tools.launch import domains
from cmas_tools.launch.processes import GROUPED_PLACEMENT, PLACEMENTS, RunError
from cmas_tools.live.options import add_foxglove_arguments, check_foxglove_arguments
from cmas_tools.scenario import ScenarioError
from cmas_tools.usage import EXIT_NEGATIVE, ArgumentParser, UsageError, run_subcommand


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
        require_safety=args.require_safety,
        allow_degraded=args.allow_degraded,
        external_robots=args.external_robots,
        foxglove=args.foxglove,
        foxglove_host=args.foxglove_host,
        foxglove_port=args.foxglove_port,
        hosts=args.hosts,
        host=args.host,
        duration=args.duration,
        simulator=args.simulator,
    )


def command(argv: list[str]) -> int:
    """``cmas run`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""
    options = parse_args(argv)
    if options.hosts is not None:  # the domain, ROS_STATIC_PEERS: before all
        from cmas_tools.launch import hosts  # noqa: PLC0415 (rclpy: only for a run over several hosts)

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
            scenario, options, gains = prepare(options)
            out = new_output_folder(options.out, f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}")
        except ScenarioError as exc:
            raise UsageError(str(exc)) from None
        if lease is not None:
            lease.note(f"cmas run {scenario.name}", str(out))
        from cmas_tools.commands.run.phases import execute  # noqa: PLC0415 (rclpy: once the input is accepted)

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
