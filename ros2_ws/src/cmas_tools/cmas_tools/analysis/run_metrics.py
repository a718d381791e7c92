"""A run's figures from its bag alone: leader tracking, follower consensus, recording integrity.

The team is read off the bag: every ``/<robot>/state`` topic is a robot, and the one with a
``/<robot>/tracking_error`` topic is the leader. Times are the messages' header stamps (simulated
seconds), so the figures do not depend on how fast the run went.

``metrics.json`` (``cmas run`` and ``cmas report`` write the same keys):

- ``leader``, ``followers.<id>``, ``consensus``: the figures of the team's series
  (:mod:`cmas_tools.analysis.team_series`); a follower's ``predicted_heading_lag`` when the bag
  folder holds the run's scenario (``run/scenario.yaml``) and its graph does not switch;
- ``latency``, ``recording`` (``sent`` by each publisher, ``recorded``, ``lost`` and ``unsent``
  per topic, never negative), ``duration`` and (from ``cmas run``) ``scenario``, ``runtime``
  (wall time, executor, layout, and the CPU of the nodes while the clock ran, in all,
  ``mission_cpu_percent_of_one_core``, and per process, ``mission_cpu_percent_by_process``);
- ``status`` (complete, interrupted, degraded, contaminated, failed) and ``health``, its counts
  and reasons (:mod:`cmas_tools.analysis.run_status`);
- ``network`` (a run with a scenario ``network:`` section only): per edge ``<source>-><target>``,
  what the receiving follower's inbound layer last reported on its ``diagnostics`` topic
  (:mod:`cmas_common.impairments`): ``offered``, ``delivered``, ``dropped``, ``duplicated``,
  ``applied``, ``delay_p50`` / ``delay_p99`` (s), ``loss_fraction`` = dropped / offered, the
  report's ``stamp``, and ``source_states_recorded``, the states of the source the bag holds
  (what there was to offer);
- ``faults`` (a ``cmas run --respawn`` run whose agent died, killed by a scheduled fault or not):
  one entry per death, ``node``, ``how``, ``died_at`` (the stamp of the dead process's last state),
  ``back_at`` (the stamp of its successor's first state), ``runner_clock_at_death`` and
  ``restarted_at`` (the runner's /clock readings when it killed or saw it dead and when it
  restarted the process: the runner reads the clock late, so these may precede ``died_at``),
  ``restart_speed`` (the speed a follower restarted from), ``missing_steps`` (control steps without
  a state of the robot between ``died_at`` and ``back_at``), ``rejoined_at`` and
  ``time_to_rejoin`` = rejoined_at - died_at (None if it did not rejoin;
  :func:`~cmas_tools.analysis.team_series.fault_rejoins`).

Each process is counted by its own identity: a publisher numbers its messages from 1, so the
messages a topic holds split into one run per process in turn (:func:`publisher_runs`). A
restarted agent's statistics are its successor's, checked against its successor's messages only;
what the bag holds of the dead process is ``recording.recorded_before_restart`` (its own count
died with it), and its deaths and returns are read from the same split (:func:`restart_gaps`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from cmas_common.atomic import write_json_atomic
from cmas_common.impairments import DIAGNOSTICS_TOPIC, report_from_values
from cmas_tools.analysis.ground_truth import simulator_metrics
from cmas_tools.analysis.run_status import (
    NOTHING_REQUIRED,
    Required,
    is_external,
    read_run_record,
    read_stats,
    recording_balance,
    run_health,
    run_status,
    sent_counts,
)
from cmas_tools.analysis.team_formation import estimate_metrics, formation_metrics, safety_metrics
from cmas_tools.analysis.team_series import (
    AgentSeries,
    LeaderTracking,
    TeamSeries,
    consensus_summary,
    fault_rejoins,
    follower_metrics,
    leader_metrics,
    predicted_heading_lags,
)
from cmas_tools.bag.reader import Bag, BagError, open_bag, raw_records, read_messages, topic_counts
from cmas_tools.scenario import Scenario, ScenarioError, load_scenario

#: The status of the states an agent's odometry watchdog publishes (``AgentNode._watchdog``, with
#: a source that is not a lockstep simulator): they answer no odometry (the pose is unknown, NaN),
#: so the series leave them out and count them.
WATCHDOG_STATUS = "stale odom"


def read_team(bag: Bag) -> TeamSeries:
    """Every robot's state series and the leader's tracking errors, from the bag."""
    topics = set(topic_counts(bag))
    robots = sorted(t.split("/")[1] for t in topics if t.count("/") == 2 and t.endswith("/state"))
    leaders = [r for r in robots if f"/{r}/tracking_error" in topics]
    if len(leaders) != 1:
        found = ", ".join(f"/{r}/state" for r in robots) or "none"
        raise BagError(
            f"{bag.path}: expected one leader (a /<robot>/state topic with a /<robot>/tracking_error "
            f"topic); state topics found: {found}; leaders found: {leaders or 'none'}"
        )
    leader = leaders[0]
    rows: dict[str, list] = {r: [] for r in robots}
    watchdog = {r: 0 for r in robots}
    errors = []
    wanted = [f"/{r}/state" for r in robots] + [f"/{leader}/tracking_error"]
    for message in read_messages(bag, wanted):
        m = message.message
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        if message.topic.endswith("/tracking_error"):
            errors.append(
                (
                    t,
                    m.x_ref,
                    m.y_ref,
                    m.heading_ref,
                    m.v_ref,
                    m.omega_ref,
                    m.e_x,
                    m.e_y,
                    m.e_s,
                    m.e_c,
                    m.v_b,
                    m.omega_b,
                    m.v_cmd,
                    m.omega_cmd,
                    float(m.zeta_clipped),
                    m.controller,
                )
            )
        elif m.status == WATCHDOG_STATUS:
            watchdog[message.topic.split("/")[1]] += 1
        else:
            rows[message.topic.split("/")[1]].append(
                (t, m.x, m.y, m.heading, m.speed, m.turn_rate, m.consensus_heading, m.consensus_speed, float(m.healthy))
                + (m.leader_x, m.leader_y, m.leader_heading, m.leader_speed, m.leader_turn_rate)
            )
    for robot, r in rows.items():
        if not r:
            raise BagError(
                f"{bag.path}: /{robot}/state holds no message"
                + (f" but {watchdog[robot]} watchdog stops" if watchdog[robot] else "")
            )
    if not errors:
        raise BagError(f"{bag.path}: /{leader}/tracking_error holds no message")
    agents = {}
    for robot in [leader] + [r for r in robots if r != leader]:
        a = np.array(rows[robot], dtype=float)
        order = np.argsort(a[:, 0], kind="stable")  # by stamp (a topic arrives in publication order anyway)
        a = a[order]
        agents[robot] = AgentSeries(
            robot, a[:, 0], a[:, 1:4], a[:, 4:6], a[:, 6:8], a[:, 8] > 0.5, watchdog[robot], a[:, 9:14]
        )
    e = np.array([row[:-1] for row in errors], dtype=float)
    e = e[np.argsort(e[:, 0], kind="stable")]
    # A truncated bag ends mid-step: keep the span every series covers, so figures compare like with like.
    lo = max([e[0, 0]] + [a.t[0] for a in agents.values()])
    hi = min([e[-1, 0]] + [a.t[-1] for a in agents.values()])
    if hi < lo:
        raise BagError(f"{bag.path}: the robots' state topics and /{leader}/tracking_error share no time span")
    agents = {robot: _trim(a, lo, hi) for robot, a in agents.items()}
    e = e[(e[:, 0] >= lo) & (e[:, 0] <= hi)]
    tracking = LeaderTracking(e[:, 0], e[:, 1:6], e[:, 6:10], e[:, 10:12], e[:, 12:14], e[:, 14] > 0.5, errors[-1][-1])
    return TeamSeries(leader, agents, tracking)


def _trim(a: AgentSeries, lo: float, hi: float) -> AgentSeries:
    keep = (a.t >= lo) & (a.t <= hi)
    if keep.all():
        return a
    estimate = a.estimate[keep] if len(a.estimate) == len(a.t) else a.estimate
    return AgentSeries(
        a.id, a.t[keep], a.pose[keep], a.command[keep], a.consensus[keep], a.healthy[keep], a.watchdog_stops, estimate
    )


def run_parameters(bag: Bag) -> dict | None:
    """The nodes' ROS parameters kept in ``<bag folder>/run/params.yaml`` by ``cmas run``, if any."""

    if bag.folder is None or not (bag.folder / "run" / "params.yaml").is_file():
        return None
    path = bag.folder / "run" / "params.yaml"
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise BagError(f"{path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise BagError(f"{path}: expected a mapping of node names to parameters")
    for name, values in data.items():
        if values is not None and not (
            isinstance(values, dict) and isinstance(values.get("ros__parameters", {}), dict)
        ):
            raise BagError(f"{path}: {name}: expected {{ros__parameters: {{...}}}}, got {values!r}")
    return {name: (values or {}).get("ros__parameters", {}) for name, values in data.items()}


def run_scenario(bag: Bag) -> Scenario | None:
    """The scenario ``cmas run`` kept in ``<bag folder>/run/scenario.yaml``, read by the scenario
    layer (:func:`cmas_tools.scenario.load_scenario`); None if the bag has no run description.
    A file there that does not load is a :class:`BagError` naming it."""
    if bag.folder is None or not (bag.folder / "run" / "scenario.yaml").is_file():
        return None
    path = bag.folder / "run" / "scenario.yaml"
    try:
        return load_scenario(path)
    except ScenarioError as exc:
        raise BagError(f"{path}: the run's scenario does not load: {exc}") from None


def publisher_runs(bag: Bag, topic: str) -> list[tuple[int, int]]:
    """The messages of ``topic`` split by publisher in turn, as (first, last) index into the
    topic's messages in log-time order: a publisher numbers its messages from 1, so a new one (a
    restarted process) begins where a sequence number does not exceed the one before it. One
    run for a bag whose sequence numbers are unknown (0)."""
    runs: list[tuple[int, int]] = []
    previous = None
    for k, record in enumerate(raw_records(bag, [topic])):
        if runs and (record.sequence == 0 or previous is None or record.sequence > previous):
            runs[-1] = (runs[-1][0], k)
        else:
            runs.append((k, k))
        previous = record.sequence or previous
    return runs


def cached_runs(bag: Bag, topic: str, cache: dict[str, list[tuple[int, int]]] | None) -> list[tuple[int, int]]:
    """:func:`publisher_runs` of ``topic``, split once per ``cache`` (None: no cache)."""
    if cache is None:
        return publisher_runs(bag, topic)
    if topic not in cache:
        cache[topic] = publisher_runs(bag, topic)
    return cache[topic]


def restart_gaps(bag: Bag, robot: str, cache: dict | None = None) -> list[tuple[float, float]]:
    """Per restart of ``robot``'s agent: (stamp of the last state of the process that ended, stamp
    of its successor's first state), from the publisher runs of ``/<robot>/state`` (split once
    per ``cache``, shared with :func:`recording_check`)."""
    topic = f"/{robot}/state"
    if not bag.topics.get(topic) or not bag.topics[topic].message_count:
        return []
    runs = cached_runs(bag, topic, cache)
    if len(runs) < 2:
        return []
    edges = {index for first, last in runs for index in (first, last)}
    stamps = {}
    for k, message in enumerate(read_messages(bag, [topic])):
        if k in edges:
            stamps[k] = message.message.header.stamp.sec + 1e-9 * message.message.header.stamp.nanosec
    return [(stamps[before[1]], stamps[after[0]]) for before, after in zip(runs, runs[1:])]


def recording_check(
    bag: Bag, stats: dict[str, dict], restarted: frozenset[str] = frozenset(), cache: dict | None = None
) -> dict:
    """What each node says it published (``stats``, from :func:`read_stats`) against what the bag
    holds: ``lost`` = max(0, sent - recorded), ``unsent`` = max(0, recorded - sent), per topic.
    For the topics of a ``restarted`` robot, the statistics are its last process's, so only that
    process's messages are theirs (:func:`publisher_runs`); the earlier processes' are
    ``recorded_before_restart``."""
    recorded = topic_counts(bag)
    sent = sent_counts(stats)
    own = dict(recorded)
    before: dict[str, int] = {}
    for topic in sent:
        if recorded.get(topic) and topic.split("/")[1] in restarted:
            runs = cached_runs(bag, topic, cache)
            if len(runs) > 1:
                own[topic] = runs[-1][1] - runs[-1][0] + 1
                before[topic] = recorded[topic] - own[topic]
    check = {"messages": int(sum(recorded.values())), "recorded": recorded, "sent": sent}
    if before:
        check["recorded_before_restart"] = before
    return check | recording_balance(sent, own)


def command_latency(bag: Bag, robots: list[str]) -> dict:
    """Per robot: odometry-to-command latency (ms), p50/p99/max, from the publishers' send times.

    Each ``cmd_vel`` is paired with the latest ``odom`` of its robot sent before it; both send
    times come from this machine's one clock, so the figure is the agent's whole reaction time
    (transport, executor, controller).
    """
    topics = [f"/{robot}/{kind}" for robot in robots for kind in ("odom", "cmd_vel")]
    sent: dict[str, list[int]] = {topic: [] for topic in topics}
    for m in read_messages(bag, topics, decode=False):  # one pass: the bag's chunks hold every topic
        sent[m.topic].append(m.publish_time_ns)
    out = {}
    for robot in robots:
        odom = np.sort(np.array(sent[f"/{robot}/odom"], dtype=np.int64))
        cmds = np.array(sent[f"/{robot}/cmd_vel"], dtype=np.int64)
        if not len(odom) or not len(cmds):
            continue
        idx = np.searchsorted(odom, cmds, side="right") - 1
        ok = idx >= 0
        lat = (cmds[ok] - odom[idx[ok]]) * 1e-6
        out[robot] = {
            "p50_ms": float(np.percentile(lat, 50)),
            "p99_ms": float(np.percentile(lat, 99)),
            "max_ms": float(lat.max()),
            "samples": int(lat.size),
        }
    return out


def network_metrics(bag: Bag) -> dict:
    """Per edge, the last report of its receiving follower (``/<robot>/diagnostics``); {} for a
    bag without reports (a run without a ``network:`` section)."""
    counts = topic_counts(bag)
    topics = sorted(t for t, n in counts.items() if n and t.count("/") == 2 and t.endswith(f"/{DIAGNOSTICS_TOPIC}"))
    if not topics:
        return {}
    last: dict[str, tuple[float, list]] = {}
    for message in read_messages(bag, topics):
        m = message.message
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        if message.topic not in last or t >= last[message.topic][0]:
            last[message.topic] = (t, list(m.status))
    edges = {}
    for _, (t, statuses) in sorted(last.items()):
        for status in statuses:
            edge = report_from_values((kv.key, kv.value) for kv in status.values)
            if not {"source", "target", "offered", "dropped"} <= set(edge):
                raise BagError(f"{bag.path}: a network report of {status.name!r} lacks source, target or counts")
            offered = int(edge["offered"])
            edge["loss_fraction"] = float(edge["dropped"]) / offered if offered else None
            edge["stamp"] = t
            edge["source_states_recorded"] = int(counts.get(f"/{edge['source']}/state", 0))
            edges[f"{edge['source']}->{edge['target']}"] = edge
    return {"edges": edges}


def run_metrics(
    bag_path: Path,
    stats_dir: Path | None = None,
    *,
    allow_truncated: bool = False,
    outcome: str | None = None,
    faults: list[dict] | None = None,
    required: Required = NOTHING_REQUIRED,
) -> dict:
    """Every figure of a run from its bag (see the module docstring for the keys); ``outcome`` is
    what the runner saw (:data:`cmas_tools.analysis.run_status.OUTCOMES`, None: not known);
    ``required``: what the run was asked to hold (:func:`run_health`)."""
    bag = open_bag(bag_path, allow_truncated=allow_truncated)
    team = read_team(bag)
    return team_metrics(bag, team, stats_dir, outcome, faults, required)


def team_metrics(
    bag: Bag,
    team: TeamSeries,
    stats_dir: Path | None = None,
    outcome: str | None = None,
    faults=None,
    required: Required = NOTHING_REQUIRED,
) -> dict:
    """:func:`run_metrics` of a bag already read; ``stats_dir`` holds the nodes' statistics;
    ``faults``: the deaths ``cmas run --respawn`` recorded (:func:`fault_rejoins`); the run's
    kind from ``run/run.json`` beside the bag (:func:`read_run_record`)."""
    stats = read_stats(stats_dir)
    run = read_run_record(bag.folder)
    scenario = run_scenario(bag)
    predicted = None
    if scenario is not None and scenario.graph_schedule is None:  # a switching graph: no one steady lag
        half = team.tracking.t >= team.tracking.t[0] + 0.5 * (team.tracking.t[-1] - team.tracking.t[0])
        predicted = predicted_heading_lags(scenario.graph(), float(np.mean(team.tracking.reference[half, 4])))
    followers = follower_metrics(team, predicted)
    restarted = frozenset(fault["node"] for fault in faults or [])
    runs: dict[str, list[tuple[int, int]]] = {}  # each restarted topic split by publisher once
    recording = recording_check(bag, stats, restarted, runs)
    gaps = {robot: restart_gaps(bag, robot, runs) for robot in restarted}
    rejoins = fault_rejoins(team, faults, gaps=gaps) if faults else None
    figures = _team_figures(team, stats, scenario, external=is_external(run))
    health = run_health(stats, recording, outcome, rejoins, required, run, figures.get("safety"))
    metrics = {
        "status": run_status(health),
        "health": health,
        "leader": leader_metrics(team),
        "followers": followers,
        "consensus": consensus_summary(followers),
        "latency": command_latency(bag, list(team.agents)),
        "recording": recording,
        "duration": float(team.tracking.t[-1] - team.tracking.t[0]),
    }
    network = network_metrics(bag)
    if network:
        metrics["network"] = network
    simulator = simulator_metrics(bag, team, stats.get("simulator", {}))
    if simulator:
        metrics["simulator"] = simulator
    metrics |= figures
    if rejoins is not None:
        metrics["faults"] = rejoins
    if bag.truncation is not None:
        metrics["truncated"] = bag.truncation.describe()
    return metrics


def _team_figures(team: TeamSeries, stats: dict[str, dict], scenario: Scenario | None, external: bool) -> dict:
    """``formation``, ``estimates`` and ``safety`` (:mod:`cmas_tools.analysis.team_formation`),
    each where the run has it; ``external``: robots outside cmas (no simulator counted contacts)."""
    figures: dict = {}
    if scenario is not None and scenario.team.places:
        figures["formation"] = formation_metrics(team, scenario.team.places)
    estimates = estimate_metrics(team)
    if estimates:
        figures["estimates"] = estimates
    filter_spec = scenario.team.safety_for(external) if scenario is not None else None  # external: on by default
    bodies = scenario.team.bodies if scenario is not None else {}
    footprints = {robot: body.footprint for robot, body in bodies.items()}
    safety = safety_metrics(team, stats, filter_spec, footprints, recorded=external)
    if safety:
        figures["safety"] = safety
    return figures


def write_run_metrics(
    bag_path: Path,
    stats_dir: Path | None = None,
    scenario=None,
    runtime: dict | None = None,
    outcome: str | None = "complete",
    faults: list[dict] | None = None,
    required: Required = NOTHING_REQUIRED,
) -> dict:
    """Compute the run's metrics and write them to ``<bag>/metrics.json`` (atomically); ``faults``:
    the deaths ``cmas run --respawn`` recorded; ``required``: ``cmas run --require-pace``,
    ``--require-safety``."""

    metrics = run_metrics(Path(bag_path), stats_dir, outcome=outcome, faults=faults, required=required)
    _describe_run(metrics, scenario, runtime)
    write_json_atomic(Path(bag_path) / "metrics.json", metrics)
    return metrics


def write_unmeasured_run(
    bag_path: Path,
    stats_dir: Path | None,
    outcome: str,
    error: str,
    scenario=None,
    runtime: dict | None = None,
    required: Required = NOTHING_REQUIRED,
) -> dict:
    """``<bag>/metrics.json`` of a run whose bag gives no figures (``error`` says why): its status
    and the health its nodes' statistics show. A run that went to its end but cannot be measured
    is ``failed``."""

    health = run_health(
        read_stats(stats_dir),
        None,
        "failed" if outcome == "complete" else outcome,
        required=required,
        run=read_run_record(Path(bag_path)),
    )
    metrics = {"status": run_status(health), "health": health, "error": error}
    _describe_run(metrics, scenario, runtime)
    write_json_atomic(Path(bag_path) / "metrics.json", metrics)
    return metrics


def _describe_run(metrics: dict, scenario, runtime: dict | None) -> None:
    if scenario is not None:
        metrics["scenario"] = {"name": scenario.name, "file": str(scenario.path)}
    if runtime is not None:
        metrics["runtime"] = runtime
