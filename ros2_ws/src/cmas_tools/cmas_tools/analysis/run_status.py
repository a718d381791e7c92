"""A run's status and health counts, from what its nodes and its recorder say (ROS-free).

``cmas run`` ends every run with one status in ``metrics.json``:

- ``complete``: the mission ran to its end and nothing made its result differ from the nominal one;
- ``recovered``: the same, but an agent died (a scheduled kill, or on its own) during it and,
  restarted (``cmas run --respawn``), came back and rejoined consensus; the run's ``faults`` say
  when (its result is that experiment's, not the fault-free one);
- ``degraded``: it ran to its end, but its result may not be the nominal one (the reasons say why);
- ``interrupted``: stopped by a signal before its end;
- ``stopped``: stopped by the team-wide stop (``/cmas/stop``, :mod:`cmas_common.team_stop`) before
  its end: every agent sent its robot a zero command and decided nothing more;
- ``contaminated``: a publisher that is not the run's own appeared on one of its topics;
- ``failed``: a node died, or the run could not start or be measured.

``unknown`` is left for ``cmas report`` on a bag without its run's statistics.

What makes a run degraded (:func:`degraded_reasons`):

- ``commands_missing`` (per robot): lockstep control steps the simulator continued without the
  robot's command after ``command_wait``;
- ``extra_commands`` (per robot): commands that answered no control step (ignored by the
  simulator: a second one in one step), and ``bad_commands`` (non-finite, ignored);
- ``watchdog_stops`` (per robot): zero commands an agent's odometry watchdog published during the
  mission (not those after its end, when the agents outlive the simulator);
- ``stale_neighbour_stops`` (per follower): control steps it stood still because a source's state
  was older than its ``neighbour_timeout``, except where that is the experiment: a follower whose
  inbound states the scenario impairs (``network:``, silences), or a source that died (a fault);
- ``pace`` (only when the run was asked to hold it, ``cmas run --require-pace``): with ``--speed K``
  > 0, more than :data:`LATE_STEPS_ALLOWED` of the control steps published more than one control
  period behind their wall deadline (the run did not hold the pace asked);
- ``safety`` (only when the run was asked to keep it, ``cmas run --require-safety``): a collision
  (between robots or with an obstacle) the simulator counted (or, beside external robots, the recorded states showed), or, with the
  safety filter on, a closest pair nearer than the filter's limit (:func:`safety_shortfall`);
- ``lost`` (per topic): messages a node sent that the bag lacks, max(0, sent - recorded), and
  ``unsent``: messages the bag holds beyond what the node sent, max(0, recorded - sent);
- ``missing_stats``: nodes that wrote no statistics (nothing above can be checked for them);
- ``team_stop`` (per robot: the mission time its agent heard ``/cmas/stop``): a stop the runner did
  not see end the run (it came at the very end, or ``cmas run`` was not there to hear it).

**Faults** (``cmas run --respawn``, :func:`cmas_tools.analysis.run_metrics.fault_rejoins`): an
injected or survived death is an experiment, not a degradation. A robot's ``commands_missing``
up to its ``missing_steps`` (the control steps between its death and its restart's first state)
count apart as ``fault_steps``; its messages are checked process by process (the successor's
statistics against the successor's messages, ``run_metrics.recording_check``), so a loss after
the restart is ``lost`` like any other; a death it did not rejoin from (speed error below
0.01 m/s to the end) is a reason (``not rejoined``). A run whose every fault was recovered from
and which has no other reason is ``recovered``.

``odom_stalls`` (per robot: pauses of the odometry a lockstep agent only logged) are counted and
shown, but change no result: the simulator waited.

**The run's kind** is what ``cmas run`` writes beside the bag (``<bag>/run/run.json``,
:func:`read_run_record`): ``simulated`` (cmas_sim drove the robots: its statistics say how far
the mission went and hold the lockstep counts) or ``external`` (robots outside cmas, ``cmas run
--external-robots``: no simulator, and the record itself says when the mission started, how far
it went and whether it completed). A bag without the file (not made by ``cmas run``) is taken as
simulated.

**Pace** is reported, not judged: in lockstep the simulator waits for every command, so a run
that fell behind real time computes the same result as one that kept up. ``late_steps``,
``max_lag_s`` and ``real_time_factor`` (simulated s / wall s reached) are in the health counts and
in every summary's ``pace`` line (:func:`pace_line`); only a run that asked for the pace
(``require_pace``) is degraded by a shortfall (:func:`pace_shortfall`). **Safety** likewise: the
closest pair, the collisions and the filter's limit are in every summary; a breach degrades only
a run that asked (:class:`Required`): the filter's guarantee holds for its model and fresh news,
so an experiment with late or lost news may breach it and still be a right run of that experiment.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TypeGuard

from cmas_tools.usage import EXIT_NEGATIVE, EXIT_OK

STATUSES = ("complete", "recovered", "interrupted", "stopped", "degraded", "contaminated", "failed")
#: What ``cmas run`` saw of the mission itself (the status adds the health counts).
OUTCOMES = ("complete", "interrupted", "stopped", "contaminated", "failed")

SIMULATOR, RECORDER = "simulator", "recorder"
#: A run's kinds (``kind`` in ``<bag>/run/run.json``).
RUN_KINDS = ("simulated", "external")

#: The share of late control steps a run at ``--speed K`` may have and still count as holding
#: real time (the definition of docs/benchmarks.md: 50 Hz held with under 1 % deadline misses).
#: On a shared machine a single step behind by a scheduling hiccup is common and, in lockstep,
#: changes no result.
LATE_STEPS_ALLOWED = 0.01


@dataclass(frozen=True)
class Required:
    """What a run was asked to hold beyond running right: its pace (``cmas run --require-pace``)
    and its safety (``--require-safety``); a shortfall of either is then a reason."""

    pace: bool = False
    safety: bool = False


#: A run asked to hold nothing beyond running right (the default).
NOTHING_REQUIRED = Required()


def read_stats(stats_dir: Path | None) -> dict[str, dict]:
    """Every ``<stats_dir>/<name>.json`` by name (``simulator``, ``recorder``, one per robot);
    {} without a folder. A file that is not a JSON object is a ``ValueError`` naming it."""
    if stats_dir is None or not Path(stats_dir).is_dir():
        return {}
    stats = {}
    for path in sorted(Path(stats_dir).glob("*.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a readable statistics file: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a JSON object")
        stats[path.stem] = data
    return stats


def read_run_record(bag_folder: Path | None) -> dict | None:
    """``<bag_folder>/run/run.json``, what ``cmas run`` says of the run: its ``kind`` (one of
    :data:`RUN_KINDS`) and, beside external robots, ``mission_start`` (ROS time, s), ``mission_time``
    (s reached), ``completed`` and ``robots``; None without the file. A file that is not such an
    object is a ``ValueError`` naming it and the field."""
    path = Path(bag_folder) / "run" / "run.json" if bag_folder is not None else None
    if path is None or not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable run record: {exc}") from None
    if not isinstance(record, dict) or record.get("kind") not in RUN_KINDS:
        kind = record.get("kind") if isinstance(record, dict) else record
        raise ValueError(f"{path}: kind: expected one of {', '.join(RUN_KINDS)}, got {kind!r}")
    return record


def sent_counts(stats: dict[str, dict]) -> dict[str, int]:
    """topic -> messages its publisher says it sent, over every node's statistics."""
    sent: dict[str, int] = {}
    for data in stats.values():
        sent.update({topic: int(n) for topic, n in data.get("published", {}).items()})
    return sent


def recording_balance(sent: dict[str, int], recorded: dict[str, int]) -> dict[str, dict[str, int]]:
    """Per topic with a sender's count: ``lost`` = max(0, sent - recorded) and ``unsent`` =
    max(0, recorded - sent), each only where non-zero; never negative."""
    lost = {t: n - recorded.get(t, 0) for t, n in sent.items() if n > recorded.get(t, 0)}
    unsent = {t: recorded.get(t, 0) - n for t, n in sent.items() if recorded.get(t, 0) > n}
    return {"lost": lost, "unsent": unsent}


def _nonzero(counts: dict) -> dict[str, int]:
    return {robot: int(n) for robot, n in counts.items() if n}


def run_health(
    stats: dict[str, dict],
    recording: dict | None = None,
    outcome: str | None = None,
    faults: list[dict] | None = None,
    required: Required = NOTHING_REQUIRED,
    run: dict | None = None,
    safety: dict | None = None,
) -> dict:
    """The health counts of a run from its nodes' statistics (:func:`read_stats`), the recording
    check (``lost``/``unsent`` per topic, as ``run_metrics.recording_check`` gives it), what the
    runner saw (one of :data:`OUTCOMES`, None if not known), the run's record
    (:func:`read_run_record`: its kind; None: simulated) and its ``safety`` figures
    (``team_formation.safety_metrics``); ``required``: what the run was asked to hold (a shortfall
    is then a reason). Per-robot counts keep only non-zero entries; ``reasons`` are
    :func:`degraded_reasons`."""
    if outcome is not None and outcome not in OUTCOMES:
        raise ValueError(f"outcome: expected one of {', '.join(OUTCOMES)}, got {outcome!r}")
    kind, sim, mission, robots = _mission(stats, run)
    missing, late = (sim or {}).get("commands_missing", {}), (sim or {}).get("late_steps", 0)
    agents = {name: data for name, data in stats.items() if name not in (SIMULATOR, RECORDER)}
    died = {fault["node"] for fault in faults or []}
    stale_stops = {  # an impaired inbound layer ("network" in its statistics) stops by design
        robot: sum(int(n) for source, n in a.get("stale_neighbour_stops", {}).items() if source not in died)
        for robot, a in agents.items()
        if "network" not in a
    }
    end = float(mission["sim_time"]) if mission is not None and "sim_time" in mission else float("inf")

    def during_mission(stamps: list) -> int:  # a stall at the last time the simulator reached is its end
        return sum(1 for t in stamps if float(t) < end - 1e-9)

    recording = recording or {}
    faults = faults or []
    fault_steps: dict[str, int] = {}
    for fault in faults:
        robot = fault["node"]
        fault_steps[robot] = fault_steps.get(robot, 0) + int(fault.get("missing_steps", 0))
    fault_steps = {r: min(n, int(missing.get(r, 0))) for r, n in fault_steps.items()}
    missing = {r: int(n) - fault_steps.get(r, 0) for r, n in missing.items()}
    health = {
        "kind": kind,
        "outcome": outcome,
        "mission_completed": bool(mission.get("completed")) if mission is not None else None,
        "sim_time": mission.get("sim_time") if mission is not None else None,
        "speed": sim.get("speed") if sim is not None else None,
        "control_steps": int(sim.get("control_steps", 0)) if sim is not None else 0,
        "commands_missing": _nonzero(missing),
        "extra_commands": _nonzero((sim or {}).get("extra_commands", {})),
        "bad_commands": _nonzero((sim or {}).get("bad_commands", {})),
        "watchdog_stops": _nonzero(
            {robot: during_mission(a.get("watchdog_stop_stamps", [])) for robot, a in agents.items()}
        ),
        "stale_neighbour_stops": _nonzero(stale_stops),
        "odom_stalls": _nonzero({robot: during_mission(a.get("odom_stall_stamps", [])) for robot, a in agents.items()}),
        "late_steps": int(late),
        "max_lag_s": (sim or {}).get("max_lag_s"),
        "real_time_factor": (sim or {}).get("real_time_factor"),
        "pace_required": required.pace,
        "safety_required": required.safety,
        "safety_shortfall": safety_shortfall(safety or {}),
        "lost": {t: int(n) for t, n in recording.get("lost", {}).items() if n > 0},
        "unsent": {t: int(n) for t, n in recording.get("unsent", {}).items() if n > 0},
        "missing_stats": ([] if mission is not None else [SIMULATOR]) + [r for r in robots if r not in agents],
        "team_stop": {robot: float(a["team_stop"]) for robot, a in agents.items() if a.get("team_stop") is not None},
    }
    if faults:
        health["faults"] = len(faults)
        health["fault_steps"] = _nonzero(fault_steps)
        health["not_rejoined"] = [f["node"] for f in faults if f.get("rejoined_at") is None]
    health["reasons"] = degraded_reasons(health)
    return health


def safety_shortfall(safety: dict) -> str | None:
    """What the run's ``safety`` figures breach, in words, or None: collisions (between robots, with
    an obstacle), and with the safety filter on, the closest pair (or, in a team of different
    robots, the closest bodies) nearer than its limit."""
    breaches = []
    if safety.get("collisions"):
        breaches.append(f"{safety['collisions']} collision(s)")
    if safety.get("obstacle_collisions"):
        breaches.append(f"{safety['obstacle_collisions']} collision(s) with an obstacle")
    if safety.get("limit_held") is False:
        if "min_gap_limit" in safety:
            closest, limit = f"closest bodies {_metres(safety.get('min_gap'))} apart", safety["min_gap_limit"]
            breaches.append(f"{closest}, the filter's clearance {limit:g} m")
        else:
            closest, limit = f"closest pair {_metres(safety.get('min_distance'))}", safety["min_distance_limit"]
            breaches.append(f"{closest}, the filter's limit {limit:g} m")
    return "; ".join(breaches) or None


def _metres(value: float | None) -> str:
    return "not measured" if value is None else f"{value:.3f} m"


def is_external(run: dict | None) -> TypeGuard[dict]:
    """Whether the run's record (:func:`read_run_record`) is of robots outside cmas."""
    return run is not None and run["kind"] == "external"


def _mission(stats: dict[str, dict], run: dict | None) -> tuple[str, dict | None, dict | None, list[str]]:
    """(kind, the simulator's statistics, the mission's record, the robots): a simulated run's
    mission is its simulator's; an external run has no simulator, its record is ``cmas run``'s
    (``mission_time`` the mission time reached)."""
    if is_external(run):
        mission = {"completed": run.get("completed"), "sim_time": run.get("mission_time")}
        return "external", None, mission, list(run.get("robots", []))
    sim = stats.get(SIMULATOR)
    return "simulated", sim, sim, list((sim or {}).get("commands_received", {}))


def _by_robot(counts: dict[str, int], what: str) -> str:
    return ", ".join(f"{robot} {n}" for robot, n in counts.items()) + f" {what}"


def degraded_reasons(health: dict) -> list[str]:
    """One phrase per reason the run's result may not be the nominal one (empty: none)."""
    reasons = []
    if health["commands_missing"]:
        reasons.append(
            "commands_missing: "
            + _by_robot(health["commands_missing"], "control step(s) continued without the robot's command")
        )
    if health["extra_commands"]:
        reasons.append("extra_commands: " + _by_robot(health["extra_commands"], "command(s) answering no control step"))
    if health["bad_commands"]:
        reasons.append("bad_commands: " + _by_robot(health["bad_commands"], "non-finite command(s)"))
    if health["watchdog_stops"]:
        reasons.append("watchdog_stops: " + _by_robot(health["watchdog_stops"], "zero command(s) for stale odometry"))
    if health.get("stale_neighbour_stops"):
        reasons.append(
            "stale_neighbour_stops: "
            + _by_robot(health["stale_neighbour_stops"], "control step(s) stopped for a neighbour's stale state")
        )
    shortfall = pace_shortfall(health)
    if shortfall is not None and health.get("pace_required"):
        reasons.append(f"pace: {shortfall} (--require-pace)")
    if health.get("safety_shortfall") and health.get("safety_required"):
        reasons.append(f"safety: {health['safety_shortfall']} (--require-safety)")
    if health["lost"]:
        reasons.append(f"lost: {sum(health['lost'].values())} message(s) sent but not recorded {health['lost']}")
    if health["unsent"]:
        reasons.append(f"unsent: {sum(health['unsent'].values())} message(s) recorded but not sent {health['unsent']}")
    if health.get("not_rejoined"):
        reasons.append(
            f"not rejoined: {', '.join(health['not_rejoined'])} did not come back in consensus after its death "
            "(speed error below 0.01 m/s to the end)"
        )
    if health["missing_stats"]:
        reasons.append(f"missing_stats: no statistics from {', '.join(health['missing_stats'])}")
    if health.get("team_stop"):
        reasons.append(
            "team_stop: "
            + ", ".join(f"{robot} at t={t:.2f} s" for robot, t in health["team_stop"].items())
            + " stopped by /cmas/stop (a zero command, no decision since)"
        )
    if health["outcome"] == "complete" and health["mission_completed"] is False:
        who = "the mission" if health.get("kind") == "external" else "the simulator"
        reasons.append(f"{who} stopped at t={health['sim_time']:g} s, before the mission's end")
    return reasons


def pace_shortfall(health: dict) -> str | None:
    """Why a run did not hold the pace it was run at (``--speed K`` > 0: more than
    :data:`LATE_STEPS_ALLOWED` of its control steps more than one control period behind their
    wall deadline); None if it held it, or had no pace to hold (``--speed 0``, no simulator)."""
    late, steps = int(health.get("late_steps") or 0), int(health.get("control_steps") or 0)
    if not health.get("speed") or late <= LATE_STEPS_ALLOWED * max(steps, 1):
        return None
    return (
        f"{late} of {steps} control steps more than one control period behind real time x{health['speed']:g} "
        f"(more than {LATE_STEPS_ALLOWED:.0%})"
    )


def pace_line(health: dict) -> str:
    """``pace: ...``: the speed asked, the real-time factor reached, the late steps and the worst
    lag, and whether the pace was held (every summary shows it; it changes the status only with
    ``require_pace``)."""
    speed, rtf = health.get("speed"), health.get("real_time_factor")
    reached = f"x{rtf:.3g} reached" if rtf is not None else "no real-time factor"
    if health.get("kind") == "external":
        return "pace: the robots' own, on wall-clock time (external robots: no simulator to pace)"
    if health.get("speed") is None:
        return f"pace: not measured ({reached})"
    if not speed:
        return f"pace: as fast as the nodes answer, {reached}"
    late, steps = int(health.get("late_steps") or 0), int(health.get("control_steps") or 0)
    lag = health.get("max_lag_s")
    worst = f", worst lag {lag:.3g} s" if lag is not None else ""
    held = "not held" if pace_shortfall(health) is not None else "held"
    required = ", required" if health.get("pace_required") else ""
    return f"pace: x{speed:g} asked, {reached}; {late} of {steps} control steps late{worst} ({held}{required})"


def run_status(health: dict) -> str:
    """The status of a run with these health counts (:func:`run_health`): the runner's outcome
    if it is not ``complete``, else ``degraded`` if there is a reason, else ``recovered`` if an
    agent died and came back, else ``complete``. Without
    a known outcome: ``unknown`` if the simulator's statistics are missing, ``interrupted`` if its
    mission did not complete (``stopped`` if the team-wide stop stopped it)."""
    outcome = health["outcome"]
    if outcome is None:
        if health["mission_completed"] is None:
            return "unknown"
        incomplete = "stopped" if health.get("team_stop") else "interrupted"
        outcome = "complete" if health["mission_completed"] else incomplete
    if outcome != "complete":
        return outcome
    if health["reasons"]:
        return "degraded"
    return "recovered" if health.get("faults") else "complete"


def exit_code(status: str, allow_degraded: bool = False, interrupt_code: int | None = None) -> int:
    """``cmas run``'s exit code (:mod:`cmas_tools.usage`): complete and recovered 0; degraded 2, or
    0 with ``allow_degraded``; stopped, failed and contaminated 2; interrupted ``interrupt_code``
    (130, 143, 129)."""
    if status in ("complete", "recovered"):
        return EXIT_OK
    if status == "degraded":
        return EXIT_OK if allow_degraded else EXIT_NEGATIVE
    if status == "interrupted":
        if interrupt_code is None:
            raise ValueError("interrupted: the signal's exit code is needed")
        return interrupt_code
    if status in ("stopped", "failed", "contaminated"):
        return EXIT_NEGATIVE
    raise ValueError(f"status: expected one of {', '.join(STATUSES)}, got {status!r}")


def count_lines(health: dict) -> list[str]:
    """The health counts, one ``name: value`` each (per-robot counts as ``robot n``, or none)."""

    def per(counts: dict) -> str:
        return ", ".join(f"{k} {n}" for k, n in counts.items()) or "none"

    rtf, speed = health.get("real_time_factor"), health.get("speed")
    asked = "as fast as the nodes answer" if not speed else f"x{speed:g} asked"
    if health.get("kind") == "external":
        asked = "external robots, wall-clock time"
    return [
        (f"real_time_factor: {rtf:.3f}" if rtf is not None else "real_time_factor: n/a") + f" ({asked})",
        f"late_steps: {health['late_steps']} of {health['control_steps']} control steps",
        f"commands_missing: {per(health['commands_missing'])}",
        f"extra_commands: {per(health['extra_commands'])}",
        f"bad_commands: {per(health['bad_commands'])}",
        f"watchdog_stops: {per(health['watchdog_stops'])}",
        f"stale_neighbour_stops: {per(health.get('stale_neighbour_stops', {}))}",
        f"odom_stalls (logged, no command sent): {per(health['odom_stalls'])}",
        f"lost: {per(health['lost'])}",
        f"unsent: {per(health['unsent'])}",
    ]


def status_lines(status: str, health: dict) -> list[str]:
    """What a summary says of the status: its line first, then its pace (:func:`pace_line`), then,
    unless complete, the reasons and the counts (:func:`count_lines`)."""
    lines = [f"status: {status}", pace_line(health)]
    if status in ("complete", "recovered"):
        return lines
    lines += [f"  - {reason}" for reason in health["reasons"]]
    lines += [f"  {line}" for line in count_lines(health)]
    return lines
