"""The checks of ``cmas run`` before anything is spawned: the scenario and its duration, the
scheduled faults, the layout's processes against the user's process limit, and the convex
leader's gain file (given, the scenario's, or synthesized and cached); each refusal a
:class:`ScenarioError`."""

from __future__ import annotations

import hashlib
import os
import sys
from dataclasses import replace
from pathlib import Path

from cmas_common.atomic import OutputError, check_writable_file
from cmas_leader.controllers import UncertifiedGainsError, make_controller
from cmas_leader.synthesis import ConfigError, load_config
from cmas_tools.commands.run.options import RunOptions, agent_processes
from cmas_tools.launch.limits import ProcessLimitError, check_process_limit
from cmas_tools.launch.processes import plan_processes
from cmas_tools.scenario import Scenario, ScenarioError, load_scenario


def prepare(options: RunOptions) -> tuple[Scenario, RunOptions, Path | None]:
    """Validate everything but the output folder; return (scenario, the options with the mission's
    duration and the grouped layout's process count resolved, gain file or None)."""
    scenario = load_scenario(options.scenario)
    if options.simulator is not None:
        scenario = replace(scenario, simulator=options.simulator)
    duration = scenario.check_duration(options.duration)
    if options.multihost is not None:
        options.multihost.hosts.robots(scenario)  # every robot on exactly one host
    options = replace(options, duration=duration, processes=agent_processes(options, scenario))
    check_processes_fit(options, scenario)
    gains = check_leader(scenario, options)
    return scenario, options, gains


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
            message = exc.message("pass --allow-uncertified") if isinstance(exc, UncertifiedGainsError) else str(exc)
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
