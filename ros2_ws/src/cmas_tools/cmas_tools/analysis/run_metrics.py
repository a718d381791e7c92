"""A run's figures from its bag alone: leader tracking, follower consensus, recording integrity.

The team is read off the bag: every ``/<robot>/state`` topic is a robot, and the one with a
``/<robot>/tracking_error`` topic is the leader. Times are the messages' header stamps (simulated
seconds), so the figures do not depend on how fast the run went.

``metrics.json`` (``cmas run`` and ``cmas report`` write the same keys):

- ``leader``: world-frame RMS of x and y over the whole run (``rms_x``, ``rms_y``) and its second
  half, settling times (position error norm and each axis below ``settle_threshold`` for good),
  heading error RMS and final value, peaks of |v| and |omega|, control energy (ZOH integral of
  v^2 + omega^2), the fraction of steps whose scheduling vector left the synthesis box;
- ``followers.<id>``: ``final_speed_error`` and ``final_heading_error`` against the leader (signed,
  last sample), their settling times, the steady heading lag (mean over the last tenth of the run)
  and, when the bag folder holds ``run/params.yaml``, the lag the graph predicts,
  omega_r (L + M)^-1 1 (errata, "Followers"); formation offsets (initial and final position
  relative to the leader, world frame); control effort and peaks;
- ``consensus``: the worst of those over the followers;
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
  a state of the robot between ``died_at`` and ``back_at``), ``rejoined_at`` (:func:`fault_rejoins`)
  and ``time_to_rejoin`` = rejoined_at - died_at (None if it did not rejoin).

Each process is counted by its own identity: a publisher numbers its messages from 1, so the
messages a topic holds split into one run per process in turn (:func:`publisher_runs`). A
restarted agent's statistics are its successor's, checked against its successor's messages only;
what the bag holds of the dead process is ``recording.recorded_before_restart`` (its own count
died with it), and its deaths and returns are read from the same split (:func:`restart_gaps`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from cmas_common.atomic import write_json_atomic
from cmas_common.impairments import DIAGNOSTICS_TOPIC, report_from_values
from cmas_tools.analysis.metrics import (
    control_energy,
    peak_abs,
    resample,
    settling_time,
    time_rms,
    tracking_summary,
    wrap_angle,
)
from cmas_tools.analysis.run_status import read_stats, recording_balance, run_health, run_status, sent_counts
from cmas_tools.bag.reader import Bag, BagError, open_bag, raw_records, read_messages, topic_counts

#: The status of the states an agent's odometry watchdog publishes (``AgentNode._watchdog``, with
#: a source that is not a lockstep simulator): they answer no odometry (the pose is unknown, NaN),
#: so the series leave them out and count them.
WATCHDOG_STATUS = "stale odom"


@dataclass(frozen=True)
class AgentSeries:
    """One robot's published states, one per control decision: t (n,), pose (n, 3), command (n, 2),
    consensus (n, 2), healthy (n,); ``watchdog_stops`` counts the watchdog's states left out."""

    id: str
    t: np.ndarray
    pose: np.ndarray
    command: np.ndarray
    consensus: np.ndarray
    healthy: np.ndarray
    watchdog_stops: int = 0


@dataclass(frozen=True)
class LeaderTracking:
    """The leader's tracking errors: t (n,), reference (n, 5: x, y, heading, v, omega), error (n, 4),
    feedback (n, 2: v_b, omega_b), command (n, 2), zeta_clipped (n,)."""

    t: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    feedback: np.ndarray
    command: np.ndarray
    zeta_clipped: np.ndarray
    controller: str


@dataclass(frozen=True)
class TeamSeries:
    leader: str
    agents: dict[str, AgentSeries]  # leader first, then followers in topic order
    tracking: LeaderTracking

    @property
    def followers(self) -> list[str]:
        return [a for a in self.agents if a != self.leader]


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
        agents[robot] = AgentSeries(robot, a[:, 0], a[:, 1:4], a[:, 4:6], a[:, 6:8], a[:, 8] > 0.5, watchdog[robot])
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
    return AgentSeries(
        a.id, a.t[keep], a.pose[keep], a.command[keep], a.consensus[keep], a.healthy[keep], a.watchdog_stops
    )


#: Settling thresholds of the figures (also written into metrics.json).
POSITION_SETTLE_M = 0.05
SPEED_SETTLE_MPS = 0.01
HEADING_SETTLE_RAD = 0.05


@dataclass(frozen=True)
class LeaderErrors:
    """The leader's tracking errors against time (world frame and body frame)."""

    t: np.ndarray
    pose: np.ndarray  # (n, 3) the leader's measured x, y, heading at the control instants
    world: np.ndarray  # (n, 2) x_ref - x, y_ref - y (m)
    heading: np.ndarray  # (n,) heading_ref - heading, wrapped to [-pi, pi) (rad)
    body: np.ndarray  # (n, 2) e_x, e_y (eq. 13, m)


def leader_errors(team: TeamSeries) -> LeaderErrors:
    tr = team.tracking
    pose = _at(team.agents[team.leader].t, team.agents[team.leader].pose, tr.t, team.leader)
    return LeaderErrors(
        tr.t, pose, tr.reference[:, :2] - pose[:, :2], wrap_angle(tr.reference[:, 2] - pose[:, 2]), tr.error[:, :2]
    )


def leader_metrics(team: TeamSeries) -> dict:
    """Tracking figures of the leader (world-frame RMS over the whole run and its second half, ...)."""

    tr = team.tracking
    err = leader_errors(team)
    summary = tracking_summary(tr.t, err.pose, tr.reference[:, :2], tr.command, settle_threshold=POSITION_SETTLE_M)
    summary["rms_x_second_half"] = summary["rms_x_after_transient"]
    summary["rms_y_second_half"] = summary["rms_y_after_transient"]
    summary["settling_time_x"] = _finite_or_none(settling_time(tr.t, err.world[:, 0], POSITION_SETTLE_M))
    summary["settling_time_y"] = _finite_or_none(settling_time(tr.t, err.world[:, 1], POSITION_SETTLE_M))
    summary["settling_time_heading"] = _finite_or_none(settling_time(tr.t, err.heading, HEADING_SETTLE_RAD))
    summary["heading_settle_threshold"] = HEADING_SETTLE_RAD
    summary["rms_heading"] = float(time_rms(tr.t, err.heading))
    summary["rms_e_x"], summary["rms_e_y"] = (float(v) for v in time_rms(tr.t, err.body))
    summary["initial_position_error"] = float(np.hypot(*err.world[0]))
    summary["final_position_error"] = float(np.hypot(*err.world[-1]))
    summary["peak_position_error"] = float(np.max(np.hypot(err.world[:, 0], err.world[:, 1])))
    summary["final_heading_error"] = float(err.heading[-1])
    summary["peak_abs_v_feedback"] = float(np.max(np.abs(tr.feedback[:, 0])))
    summary["peak_abs_omega_feedback"] = float(np.max(np.abs(tr.feedback[:, 1])))
    summary["controller"] = tr.controller
    summary["zeta_clipped_fraction"] = float(np.mean(tr.zeta_clipped))
    summary["samples"] = int(len(tr.t))
    summary["watchdog_stops"] = int(team.agents[team.leader].watchdog_stops)
    return summary


@dataclass(frozen=True)
class ConsensusErrors:
    """One follower's consensus states minus the leader's, at the follower's instants."""

    t: np.ndarray
    heading: np.ndarray  # (n,) consensus heading - leader's (rad, both unwrapped)
    speed: np.ndarray  # (n,) consensus speed - leader's (m/s)


def consensus_errors(team: TeamSeries, follower: str) -> ConsensusErrors:
    f = team.agents[follower]
    lead = _at(team.agents[team.leader].t, team.agents[team.leader].consensus, f.t, team.leader)
    gap = f.consensus - lead
    return ConsensusErrors(f.t, gap[:, 0], gap[:, 1])


def follower_metrics(team: TeamSeries, predicted_lag: dict[str, float] | None = None) -> dict:
    """Per follower: final speed and heading consensus errors against the leader, and more.

    The heading error of a follower on a circle does not go to zero: it settles to a constant lag
    (errata, "Followers"). ``heading_lag`` is its mean over the last tenth of the run, and
    ``heading_settling_time`` the time after which the error stays within
    ``HEADING_SETTLE_RAD`` of that lag. ``predicted_lag`` (from the graph) is reported beside it.
    """

    leader = team.agents[team.leader]
    out = {}
    for fid in team.followers:
        f = team.agents[fid]
        gap = consensus_errors(team, fid)
        tail = gap.t >= gap.t[0] + 0.9 * (gap.t[-1] - gap.t[0])
        lag = float(np.mean(gap.heading[tail]))
        start = _at(leader.t, leader.pose, f.t[:1], team.leader)[0]
        end = _at(leader.t, leader.pose, f.t[-1:], team.leader)[0]
        offset0, offset1 = f.pose[0, :2] - start[:2], f.pose[-1, :2] - end[:2]
        entry = {
            "final_speed_error": float(gap.speed[-1]),
            "final_heading_error": float(gap.heading[-1]),
            "peak_abs_speed_error": float(np.max(np.abs(gap.speed))),
            "speed_settling_time": _finite_or_none(settling_time(gap.t, gap.speed, SPEED_SETTLE_MPS)),
            "heading_lag": lag,
            "heading_settling_time": _finite_or_none(settling_time(gap.t, gap.heading - lag, HEADING_SETTLE_RAD)),
            "initial_offset": [float(v) for v in offset0],
            "final_offset": [float(v) for v in offset1],
            "initial_distance": float(np.hypot(*offset0)),
            "final_distance": float(np.hypot(*offset1)),
            "peak_v": peak_abs(f.command[:, 0]),
            "peak_omega": peak_abs(f.command[:, 1]),
            "control_energy": control_energy(f.t, f.command[:, 0], f.command[:, 1]),
            "unhealthy_steps": int(np.sum(~f.healthy)),
            "watchdog_stops": int(f.watchdog_stops),
            "samples": int(len(f.t)),
        }
        if predicted_lag and fid in predicted_lag:
            entry["predicted_heading_lag"] = float(predicted_lag[fid])
        out[fid] = entry
    return out


def consensus_summary(followers: dict) -> dict:
    """The worst follower figures: what a table row of a run shows."""
    if not followers:
        return {}

    def worst(key):
        values = [f[key] for f in followers.values()]
        return None if any(v is None for v in values) else float(max(values))

    return {
        "max_abs_final_speed_error": float(max(abs(f["final_speed_error"]) for f in followers.values())),
        "max_abs_final_heading_error": float(max(abs(f["final_heading_error"]) for f in followers.values())),
        "max_abs_heading_lag": float(max(abs(f["heading_lag"]) for f in followers.values())),
        "speed_settling_time": worst("speed_settling_time"),
        "heading_settling_time": worst("heading_settling_time"),
        "speed_settle_threshold": SPEED_SETTLE_MPS,
        "heading_settle_threshold": HEADING_SETTLE_RAD,
    }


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


def follower_graph(params: dict) -> dict[str, dict]:
    """{follower: {"leader_weight": m_i, "neighbours": {j: a_ij}}} from the run's parameters."""
    graph = {}
    for name, p in params.items():
        if not name.endswith("/controller") or "leader_weight" not in p:
            continue
        names = [n for n in p.get("neighbours", []) if n]
        weights = [float(w) for w in p.get("neighbour_weights", [])][: len(names)]
        graph[name.strip("/").split("/")[0]] = {
            "leader_weight": float(p["leader_weight"]),
            "neighbours": dict(zip(names, weights)),
        }
    return graph


def predicted_heading_lags(graph: dict[str, dict], omega_r: float) -> dict[str, float]:
    """Steady heading of each follower minus the leader's when the leader turns at ``omega_r``:
    -omega_r (L + M)^-1 1 (consensus minus leader, so a lag is negative for omega_r > 0)."""
    ids = sorted(graph)
    index = {fid: k for k, fid in enumerate(ids)}
    n = len(ids)
    lm = np.zeros((n, n))
    for fid, g in graph.items():
        i = index[fid]
        lm[i, i] += g["leader_weight"]
        for j, a in g["neighbours"].items():
            if j in index:
                lm[i, i] += a
                lm[i, index[j]] -= a
    try:
        lag = -omega_r * np.linalg.solve(lm, np.ones(n))
    except np.linalg.LinAlgError:
        return {}
    return {fid: float(lag[index[fid]]) for fid in ids}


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


def restart_gaps(bag: Bag, robot: str) -> list[tuple[float, float]]:
    """Per restart of ``robot``'s agent: (stamp of the last state of the process that ended, stamp
    of its successor's first state), from the publisher runs of ``/<robot>/state``."""
    topic = f"/{robot}/state"
    if not bag.topics.get(topic) or not bag.topics[topic].message_count:
        return []
    runs = publisher_runs(bag, topic)
    if len(runs) < 2:
        return []
    edges = {index for first, last in runs for index in (first, last)}
    stamps = {}
    for k, message in enumerate(read_messages(bag, [topic])):
        if k in edges:
            stamps[k] = message.message.header.stamp.sec + 1e-9 * message.message.header.stamp.nanosec
    return [(stamps[before[1]], stamps[after[0]]) for before, after in zip(runs, runs[1:])]


def recording_check(bag: Bag, stats: dict[str, dict], restarted: frozenset[str] = frozenset()) -> dict:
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
            runs = publisher_runs(bag, topic)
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
    out = {}
    for robot in robots:
        odom = np.array(
            [m.publish_time_ns for m in read_messages(bag, [f"/{robot}/odom"], decode=False)], dtype=np.int64
        )
        cmds = np.array(
            [m.publish_time_ns for m in read_messages(bag, [f"/{robot}/cmd_vel"], decode=False)], dtype=np.int64
        )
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
    require_pace: bool = False,
) -> dict:
    """Every figure of a run from its bag (see the module docstring for the keys); ``outcome`` is
    what the runner saw (:data:`cmas_tools.analysis.run_status.OUTCOMES`, None: not known);
    ``require_pace``: the run was asked to hold its speed (:func:`run_health`)."""
    bag = open_bag(bag_path, allow_truncated=allow_truncated)
    team = read_team(bag)
    return team_metrics(bag, team, stats_dir, outcome, faults, require_pace)


#: A follower is back in consensus when its speed error |v_i - v_leader| is below this (m/s).
REJOIN_SPEED_ERROR = 0.01


def fault_rejoins(
    team: TeamSeries,
    records: list[dict],
    tolerance: float = REJOIN_SPEED_ERROR,
    gaps: dict[str, list[tuple[float, float]]] | None = None,
) -> list[dict]:
    """Each death of ``records`` (``node``, ``died_at``, ...: :class:`cmas_tools.launch.processes.Faults`)
    with ``missing_steps``, ``rejoined_at`` and ``time_to_rejoin``. When it died and came back:
    the robot's restart gap (``gaps``, :func:`restart_gaps`: where one process's states end and
    the next's begin) nearest to the runner's clock reading; without one, the gap in its state
    series nearest to it. A follower has rejoined at the first of its states after the death from
    which its speed error |v_i - v_leader| stays below ``tolerance`` to the end of the bag; the
    leader, at the first instant after its death from which every follower's does (None: not
    rejoined)."""
    out = []
    for record in records:
        died = float(record["died_at"])
        robot = record["node"]
        entry = dict(record)
        series = team.agents.get(robot)
        entry["missing_steps"] = 0
        entry["runner_clock_at_death"] = died
        if series is not None and len(series.t) > 2:
            dt = float(np.median(np.diff(series.t)))
            candidates = list((gaps or {}).get(robot, []))
            if not candidates:  # the gaps of its state series
                candidates = [
                    (float(series.t[g]), float(series.t[g + 1])) for g in np.flatnonzero(np.diff(series.t) > 1.5 * dt)
                ]
            if candidates:
                last, first = min(candidates, key=lambda gap: abs(gap[0] - died))
                died = last  # its last state before the death
                entry["died_at"] = died
                entry["back_at"] = first  # its first state after the restart
                entry["missing_steps"] = max(0, round((first - last) / dt) - 1)
        followers = [robot] if robot != team.leader else team.followers
        rejoined = None
        if robot in team.agents:
            times: list[float] = []
            for fid in followers:
                err = consensus_errors(team, fid)
                later = err.t > died + 1e-9
                t, bad = err.t[later], ~(np.abs(err.speed[later]) < tolerance)
                if not len(t) or bad[-1]:
                    times = []
                    break
                times.append(float(t[np.flatnonzero(bad)[-1] + 1]) if bad.any() else float(t[0]))
            rejoined = max(times) if times else None
        entry["rejoined_at"] = rejoined
        entry["time_to_rejoin"] = rejoined - died if rejoined is not None else None
        out.append(entry)
    return out


def team_metrics(
    bag: Bag,
    team: TeamSeries,
    stats_dir: Path | None = None,
    outcome: str | None = None,
    faults=None,
    require_pace: bool = False,
) -> dict:
    """:func:`run_metrics` of a bag already read; ``stats_dir`` holds the nodes' statistics;
    ``faults``: the deaths ``cmas run --respawn`` recorded (:func:`fault_rejoins`)."""
    stats = read_stats(stats_dir)
    params = run_parameters(bag)
    predicted = None
    switching = any("graph_schedule" in p for p in params.values()) if params else False
    if params and not switching:  # a switching graph has no one steady lag to predict
        half = team.tracking.t >= team.tracking.t[0] + 0.5 * (team.tracking.t[-1] - team.tracking.t[0])
        predicted = predicted_heading_lags(follower_graph(params), float(np.mean(team.tracking.reference[half, 4])))
    followers = follower_metrics(team, predicted)
    restarted = frozenset(fault["node"] for fault in faults or [])
    recording = recording_check(bag, stats, restarted)
    gaps = {robot: restart_gaps(bag, robot) for robot in restarted}
    rejoins = fault_rejoins(team, faults, gaps=gaps) if faults else None
    health = run_health(stats, recording, outcome, rejoins, require_pace)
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
    if rejoins is not None:
        metrics["faults"] = rejoins
    if bag.truncation is not None:
        metrics["truncated"] = bag.truncation.describe()
    return metrics


def write_run_metrics(
    bag_path: Path,
    stats_dir: Path | None = None,
    scenario=None,
    runtime: dict | None = None,
    outcome: str | None = "complete",
    faults: list[dict] | None = None,
    require_pace: bool = False,
) -> dict:
    """Compute the run's metrics and write them to ``<bag>/metrics.json`` (atomically); ``faults``:
    the deaths ``cmas run --respawn`` recorded; ``require_pace``: ``cmas run --require-pace``."""

    metrics = run_metrics(Path(bag_path), stats_dir, outcome=outcome, faults=faults, require_pace=require_pace)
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
    require_pace: bool = False,
) -> dict:
    """``<bag>/metrics.json`` of a run whose bag gives no figures (``error`` says why): its status
    and the health its nodes' statistics show. A run that went to its end but cannot be measured
    is ``failed``."""

    health = run_health(
        read_stats(stats_dir), None, "failed" if outcome == "complete" else outcome, require_pace=require_pace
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


def _finite_or_none(value: float) -> float | None:
    return None if not np.isfinite(value) else float(value)


def _at(t_source: np.ndarray, values: np.ndarray, t_target: np.ndarray, robot: str) -> np.ndarray:
    """``values`` at the instants ``t_target``: exact stamp matches (every agent publishes at the
    control instants), linear interpolation otherwise."""

    idx = np.clip(np.searchsorted(t_source, t_target), 0, len(t_source) - 1)
    if np.allclose(t_source[idx], t_target, atol=1e-6):
        return values[idx]
    try:
        return resample(t_target, t_source, values)
    except ValueError as exc:
        raise BagError(f"/{robot}/state does not cover the instants needed: {exc}") from None
