"""A run's figures from its bag alone: leader tracking, follower consensus, recording integrity.

The team is read off the bag: every ``/<robot>/state`` topic is a robot, and the one with a
``/<robot>/tracking_error`` topic is the leader. Times are the messages' header stamps (simulated
seconds), so the figures do not depend on how fast the run went.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bag_reader import Bag, BagError, open_bag, read_messages, topic_counts


@dataclass(frozen=True)
class AgentSeries:
    """One robot's published states: t (n,), pose (n, 3), command (n, 2), consensus (n, 2), healthy (n,)."""

    id: str
    t: np.ndarray
    pose: np.ndarray
    command: np.ndarray
    consensus: np.ndarray
    healthy: np.ndarray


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
        raise BagError(f"{bag.path}: expected one leader (a /<robot>/state topic with a /<robot>/tracking_error "
                       f"topic); state topics found: {found}; leaders found: {leaders or 'none'}")
    leader = leaders[0]
    rows: dict[str, list] = {r: [] for r in robots}
    errors = []
    wanted = [f"/{r}/state" for r in robots] + [f"/{leader}/tracking_error"]
    for message in read_messages(bag, wanted):
        m = message.message
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        if message.topic.endswith("/tracking_error"):
            errors.append((t, m.x_ref, m.y_ref, m.heading_ref, m.v_ref, m.omega_ref, m.e_x, m.e_y, m.e_s, m.e_c,
                           m.v_b, m.omega_b, m.v_cmd, m.omega_cmd, float(m.zeta_clipped), m.controller))
        else:
            rows[message.topic.split("/")[1]].append(
                (t, m.x, m.y, m.heading, m.speed, m.turn_rate, m.consensus_heading, m.consensus_speed, float(m.healthy)))
    for robot, r in rows.items():
        if not r:
            raise BagError(f"{bag.path}: /{robot}/state holds no message")
    if not errors:
        raise BagError(f"{bag.path}: /{leader}/tracking_error holds no message")
    agents = {}
    for robot in [leader] + [r for r in robots if r != leader]:
        a = np.array(rows[robot], dtype=float)
        agents[robot] = AgentSeries(robot, a[:, 0], a[:, 1:4], a[:, 4:6], a[:, 6:8], a[:, 8] > 0.5)
    e = np.array([row[:-1] for row in errors], dtype=float)
    tracking = LeaderTracking(e[:, 0], e[:, 1:6], e[:, 6:10], e[:, 10:12], e[:, 12:14], e[:, 14] > 0.5, errors[-1][-1])
    return TeamSeries(leader, agents, tracking)


def leader_metrics(team: TeamSeries) -> dict:
    """Tracking figures of the leader (world-frame RMS over the whole run and its second half, ...)."""
    from .metrics import tracking_summary

    tr = team.tracking
    states = team.agents[team.leader]
    pose = _at(states.t, states.pose, tr.t, team.leader)
    summary = tracking_summary(tr.t, pose, tr.reference[:, :2], tr.command)
    summary["rms_x_second_half"] = summary["rms_x_after_transient"]
    summary["rms_y_second_half"] = summary["rms_y_after_transient"]
    summary["controller"] = tr.controller
    summary["zeta_clipped_fraction"] = float(np.mean(tr.zeta_clipped))
    summary["samples"] = int(len(tr.t))
    return summary


def follower_metrics(team: TeamSeries) -> dict:
    """Per follower: final speed and heading consensus errors against the leader, and more."""
    leader = team.agents[team.leader]
    out = {}
    for fid in team.followers:
        f = team.agents[fid]
        lead = _at(leader.t, leader.consensus, f.t, team.leader)
        gap = f.consensus - lead
        out[fid] = {
            "final_speed_error": float(gap[-1, 1]),
            "final_heading_error": float(gap[-1, 0]),
            "peak_abs_speed_error": float(np.max(np.abs(gap[:, 1]))),
            "unhealthy_steps": int(np.sum(~f.healthy)),
            "samples": int(len(f.t)),
        }
    return out


def recording_check(bag: Bag, stats_dir: Path | None) -> dict:
    """What each node says it published, against what the bag holds (lost = sent - recorded)."""
    recorded = topic_counts(bag)
    sent: dict[str, int] = {}
    if stats_dir is not None and stats_dir.is_dir():
        import json

        for f in sorted(stats_dir.glob("*.json")):
            data = json.loads(f.read_text())
            sent.update(data.get("published", {}))
    lost = {topic: n - recorded.get(topic, 0) for topic, n in sent.items() if n != recorded.get(topic, 0)}
    return {"messages": int(sum(recorded.values())), "recorded": recorded, "sent": sent, "lost": lost}


def command_latency(bag: Bag, robots: list[str]) -> dict:
    """Per robot: odometry-to-command latency (ms), p50/p99/max, from the publishers' send times.

    Each ``cmd_vel`` is paired with the latest ``odom`` of its robot sent before it; both send
    times come from this machine's one clock, so the figure is the agent's whole reaction time
    (transport, executor, controller).
    """
    out = {}
    for robot in robots:
        odom = np.array([m.publish_time_ns for m in read_messages(bag, [f"/{robot}/odom"], decode=False)], dtype=np.int64)
        cmds = np.array([m.publish_time_ns for m in read_messages(bag, [f"/{robot}/cmd_vel"], decode=False)], dtype=np.int64)
        if not len(odom) or not len(cmds):
            continue
        idx = np.searchsorted(odom, cmds, side="right") - 1
        ok = idx >= 0
        lat = (cmds[ok] - odom[idx[ok]]) * 1e-6
        out[robot] = {"p50_ms": float(np.percentile(lat, 50)), "p99_ms": float(np.percentile(lat, 99)),
                      "max_ms": float(lat.max()), "samples": int(lat.size)}
    return out


def run_metrics(bag_path: Path, stats_dir: Path | None = None) -> dict:
    bag = open_bag(bag_path)
    team = read_team(bag)
    return {
        "leader": leader_metrics(team),
        "followers": follower_metrics(team),
        "latency": command_latency(bag, list(team.agents)),
        "recording": recording_check(bag, stats_dir),
        "duration": float(team.tracking.t[-1] - team.tracking.t[0]),
    }


def write_run_metrics(bag_path: Path, stats_dir: Path | None = None, scenario=None, runtime: dict | None = None) -> dict:
    """Compute the run's metrics and write them to ``<bag>/metrics.json`` (atomically)."""
    from cmas_leader.ros_shell import write_json_atomic

    metrics = run_metrics(Path(bag_path), stats_dir)
    if scenario is not None:
        metrics["scenario"] = {"name": scenario.name, "file": str(scenario.path)}
    if runtime is not None:
        metrics["runtime"] = runtime
    write_json_atomic(Path(bag_path) / "metrics.json", metrics)
    return metrics


def _at(t_source: np.ndarray, values: np.ndarray, t_target: np.ndarray, robot: str) -> np.ndarray:
    """``values`` at the instants ``t_target``: exact stamp matches (every agent publishes at the
    control instants), linear interpolation otherwise."""
    from .metrics import resample

    idx = np.clip(np.searchsorted(t_source, t_target), 0, len(t_source) - 1)
    if np.allclose(t_source[idx], t_target, atol=1e-6):
        return values[idx]
    try:
        return resample(t_target, t_source, values)
    except ValueError as exc:
        raise BagError(f"/{robot}/state does not cover the instants needed: {exc}") from None
