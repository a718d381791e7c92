"""A team's series and their figures: plain numpy, no bag.

What a run of the team is as arrays (:class:`TeamSeries`: every robot's published states, the
leader's tracking errors) and the figures of ``metrics.json`` computed from them. Both the bag
reader (:mod:`cmas_tools.analysis.run_metrics`, a ROS run) and the team offline
(:mod:`cmas_tools.analysis.team_offline`, the same team without ROS) fill a :class:`TeamSeries`
and call these functions, so their figures are the same computation.

- ``leader`` (:func:`leader_metrics`): world-frame RMS of x and y over the whole run (``rms_x``,
  ``rms_y``) and its second half, settling times (position error norm and each axis below
  ``settle_threshold`` for good), heading error RMS and final value, peaks of |v| and |omega|,
  control energy (ZOH integral of v^2 + omega^2), the fraction of steps whose scheduling vector
  left the synthesis box;
- ``followers.<id>`` (:func:`follower_metrics`): ``final_speed_error`` and
  ``final_heading_error`` against the leader (signed, last sample), their settling times, the
  steady heading lag (mean over the last tenth of the run) and, given the graph, the lag it
  predicts, omega_r (L + M)^-1 1 (:func:`predicted_heading_lags`; errata, "Followers");
  formation offsets (initial and final position relative to the leader, world frame); control
  effort and peaks;
- ``consensus`` (:func:`consensus_summary`): the worst of those over the followers;
- ``faults`` (:func:`fault_rejoins`): when each robot that died rejoined the consensus.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cmas_common.angles import wrap_angle
from cmas_follower.delay_margin import ramp_lag
from cmas_follower.graph import CommunicationGraph, GraphError
from cmas_tools.analysis.metrics import (
    control_energy,
    peak_abs,
    resample,
    settling_time,
    time_rms,
    tracking_summary,
)


@dataclass(frozen=True)
class AgentSeries:
    """One robot's published states, one per control decision: t (n,), pose (n, 3), command (n, 2),
    consensus (n, 2), healthy (n,), the leader estimate it shared (n, 5: x, y, heading, v, omega;
    NaN where none); ``watchdog_stops`` counts the watchdog's states left out."""

    id: str
    t: np.ndarray
    pose: np.ndarray
    command: np.ndarray
    consensus: np.ndarray
    healthy: np.ndarray
    watchdog_stops: int = 0
    estimate: np.ndarray = field(default_factory=lambda: np.full((0, 5), np.nan))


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


def predicted_heading_lags(graph: CommunicationGraph, omega_r: float) -> dict[str, float]:
    """Steady heading of each follower minus the leader's when the leader turns at ``omega_r``:
    -omega_r (L + M)^-1 1 (:func:`cmas_follower.delay_margin.ramp_lag` of the graph's L + M;
    consensus minus leader, so a lag is negative for omega_r > 0); {} if some follower has no
    path from the leader (no steady lag)."""
    try:
        lag = -omega_r * ramp_lag(graph)
    except (GraphError, np.linalg.LinAlgError):
        return {}
    return {str(fid): float(lag[graph.index(fid)]) for fid in graph.followers}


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
        raise ValueError(f"/{robot}/state does not cover the instants needed: {exc}") from None
