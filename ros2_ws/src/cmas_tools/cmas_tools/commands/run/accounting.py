"""What a run leaves and says once its nodes stopped: its description in the bag, its status
and figures, the summary, the exit code.

The bag folder gets ``run/`` (what made the run and ``run.json``, its kind) and ``metrics.json``
with the run's ``status`` (complete, degraded, interrupted, stopped, contaminated, failed),
``health`` counts (:mod:`cmas_tools.analysis.run_status`) and ``runtime``
(with ``layout``, ``processes``, ``agent_processes``, ``nodes_by_process``); the summary printed
starts with the status, then the layout. A disk that fills during the run ends it ``failed`` with
one line saying so and what it left (the bag cut short, which readers refuse as truncated); every
file the runner writes is whole or absent.
"""

from __future__ import annotations

import errno
import os
import resource
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from cmas_common.atomic import copy_file_atomic, out_of_space, write_json_atomic
from cmas_tools.analysis.ground_truth import simulator_lines
from cmas_tools.analysis.run_metrics import write_run_metrics, write_unmeasured_run
from cmas_tools.analysis.run_status import exit_code, status_lines
from cmas_tools.bag.reader import BagError, open_bag
from cmas_tools.commands.run.options import RunOptions
from cmas_tools.launch import external
from cmas_tools.launch.processes import Child, Ending, death_notice, teardown_timed_out
from cmas_tools.scenario import Scenario
from cmas_tools.usage import EXIT_OK, interrupt_exit_code

if TYPE_CHECKING:
    from cmas_tools.commands.run.phases import Course, RunFiles, Runner, Team


def account(
    scenario: Scenario,
    options: RunOptions,
    files: RunFiles,
    gains: Path | None,
    team: Team,
    runner: Runner,
    course: Course,
) -> int:
    """What the run leaves and says: the run's description in the bag (its kind and, beside
    external robots, its mission's record), its status and figures in ``metrics.json``, the
    summary, the exit code."""
    out = files.out
    record = {"kind": "simulated"}
    if options.external_robots:  # no simulator: cmas run keeps the mission's record
        record = external.mission_record(
            scenario, course.outcome, course.mission_start, time.time(), options.mission_duration
        )
    runtime = runtime_record(scenario, options, files, team, course)
    bag = out / "bag"
    own_errors: list[OSError] = []  # what this process could not write
    if bag.is_dir():
        try:
            keep_run_description(bag, scenario, files.params_file, gains, record)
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
    its errors: the outcome's message, every other process that failed while stopping, the other
    hosts' failures (each makes a complete run failed). A full disk makes any run but an interrupted one
    failed, and is said once, last; else the errors are printed here."""
    outcome = course.outcome
    status = outcome.status
    errors = [] if outcome.ending in (Ending.COMPLETE, Ending.INTERRUPTED, Ending.STOPPED) else [outcome.message]
    failed = [
        c
        for c in team.children
        if c.process.returncode not in (0, -signal.SIGINT)
        and not teardown_timed_out(c)
        and not c.replaced
        and c.name != outcome.process  # its death is the outcome's message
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
            bag, out / "stats", scenario, runtime, outcome, faults=faults, required=options.required
        )
    except (BagError, ValueError, OSError) as exc:
        if not quiet:
            print(f"cmas run: error: no metrics for this run: {exc}", file=sys.stderr)
        try:
            if bag.is_dir():
                return write_unmeasured_run(
                    bag, out / "stats", outcome, str(exc), scenario, runtime, required=options.required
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


def keep_run_description(bag: Path, scenario: Scenario, params_file: Path, gains: Path | None, record: dict) -> None:
    """Copy what made the run into ``<bag>/run/`` (the nodes' parameters, the scenario, the gain
    file) and write its ``record`` there (``run.json``: its kind,
    :func:`cmas_tools.analysis.run_status.read_run_record`), so replay and report need nothing but
    the bag folder."""

    folder = bag / "run"
    folder.mkdir(exist_ok=True)
    copy_file_atomic(params_file, folder / "params.yaml")  # whole or absent, also on a full disk
    copy_file_atomic(scenario.path, folder / "scenario.yaml")
    if gains is not None:
        copy_file_atomic(gains, folder / "gains.json")
    write_json_atomic(folder / "run.json", record)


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


def team_lines(metrics: dict) -> list[str]:
    """The followers' lines (against their places in a formation, against the leader otherwise)
    and the safety line (the closest pair, collisions, the filter's limit)."""
    formation = metrics.get("formation")
    if formation:
        lines = [
            f"{fid}: formation error {f['final_error']:.4f} m at the end, RMS {f['rms_error_second_half']:.2e} m over "
            f"the second half, within 5 cm from "
            + ("never" if f["settling_time"] is None else f"{f['settling_time']:.2f} s")
            for fid, f in formation.items()
        ]
    else:
        lines = [
            f"{fid}: final speed error {f['final_speed_error']:+.4f} m/s, heading error {f['final_heading_error']:+.4f} rad"
            for fid, f in metrics["followers"].items()
        ]
    safety = metrics.get("safety", {})
    if safety.get("min_distance") is not None:
        pair = " and ".join(safety.get("min_distance_pair") or [])
        text = f"closest pair {safety['min_distance']:.3f} m ({pair} at {safety['min_distance_time']:.2f} s)"
        if "collisions" in safety:
            text += f", {safety['collisions']} collisions"
        held = ("held" if safety.get("limit_held") else "NOT held") + (
            ", required" if metrics.get("health", {}).get("safety_required") else ""
        )
        if "min_gap_limit" in safety:  # robots of different sizes: the gap between their bodies
            gap_pair = " and ".join(safety.get("min_gap_pair") or [])
            text += (
                f"; closest bodies {safety['min_gap']:.3f} m apart ({gap_pair} at {safety['min_gap_time']:.2f} s), "
                f"filter clearance {safety['min_gap_limit']:g} m {held}"
            )
        elif "min_distance_limit" in safety:
            text += f"; filter limit {safety['min_distance_limit']:g} m {held}"
        lines.append(f"safety: {text}")
    return lines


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
    for line in team_lines(metrics) + simulator_lines(metrics):
        print(f"run: {line}")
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
