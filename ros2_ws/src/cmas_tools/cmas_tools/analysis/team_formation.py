"""The team's figures beyond Section 5: formation, leader estimates and safety (ROS-free).

- **formation** (``protocol: formation``): per follower the distance to its place, the place
  computed from the leader's recorded state (:func:`cmas_follower.formation.place_reference`:
  its pose and commanded v, omega); the time from which it stays within 5 cm, the RMS over the
  second half, and the heading error against the place's own path, its mean magnitude over the
  second half (the steady state);
- **estimates** (the observer on): per follower the error of the leader estimate it shares
  against the leader's state at the same stamp (position, heading, v, omega);
- **safety**: the simulator's contacts from the true poses (:class:`cmas_sim.sensing.ContactMonitor`:
  the smallest distance between two centres with its time and pair, collisions), and per robot
  the filter's activity from its statistics (the fraction of steps it changed the command, its
  largest change).
"""

from __future__ import annotations

import numpy as np

from cmas_common.angles import wrap_angle
from cmas_follower.formation import place_reference
from cmas_tools.analysis.metrics import settling_time, time_rms
from cmas_tools.analysis.team_series import POSITION_SETTLE_M, TeamSeries, _at, _finite_or_none
from cmas_tools.scenario_team import DEFAULT_FOOTPRINT

__all__ = [
    "estimate_metrics",
    "formation_errors",
    "formation_metrics",
    "pair_distances",
    "recorded_contacts",
    "safety_metrics",
]


def formation_errors(team: TeamSeries, follower: str, place) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, distance to the place (m), heading error against the place's path (rad)) of ``follower``."""
    f = team.agents[follower]
    leader = team.agents[team.leader]
    pose = _at(leader.t, leader.pose, f.t, team.leader)
    command = _at(leader.t, leader.command, f.t, team.leader)
    places = np.array([place_reference((*p, *c), place) for p, c in zip(pose.tolist(), command.tolist(), strict=True)])
    distance = np.hypot(places[:, 0] - f.pose[:, 0], places[:, 1] - f.pose[:, 1])
    return f.t, distance, wrap_angle(places[:, 2] - f.pose[:, 2])


def formation_metrics(team: TeamSeries, places: dict[str, tuple[float, float]]) -> dict:
    """Per follower with a place: how close it came and stayed (module docstring)."""
    out = {}
    for fid, place in places.items():
        t, distance, heading = formation_errors(team, fid, place)
        half = t >= t[0] + 0.5 * (t[-1] - t[0])
        out[fid] = {
            "place": [float(v) for v in place],
            "final_error": float(distance[-1]),
            "peak_error_second_half": float(np.max(distance[half])),
            "rms_error_second_half": float(time_rms(t[half], distance[half])),
            "settling_time": _finite_or_none(settling_time(t, distance, POSITION_SETTLE_M)),
            "settle_threshold": POSITION_SETTLE_M,
            "mean_abs_heading_error_second_half": float(np.mean(np.abs(heading[half]))),
        }
    return out


def estimate_metrics(team: TeamSeries) -> dict:
    """Per follower that shares a leader estimate: its errors against the leader's state."""
    leader = team.agents[team.leader]
    truth = np.column_stack([leader.pose, leader.command])
    out = {}
    for fid in team.followers:
        f = team.agents[fid]
        shared = np.isfinite(f.estimate).all(axis=1)
        if not shared.any():
            continue
        t, estimate = f.t[shared], f.estimate[shared]
        true = _at(leader.t, truth, t, team.leader)
        position = np.hypot(*(estimate[:, :2] - true[:, :2]).T)
        heading = wrap_angle(estimate[:, 2] - true[:, 2])
        half = t >= t[0] + 0.5 * (t[-1] - t[0])
        out[fid] = {
            "rms_position_error_second_half": float(time_rms(t[half], position[half])),
            "peak_position_error": float(np.max(position)),
            "rms_heading_error_second_half": float(time_rms(t[half], heading[half])),
            "final_speed_error": float(estimate[-1, 3] - true[-1, 3]),
            "final_turn_rate_error": float(estimate[-1, 4] - true[-1, 4]),
            "shared_fraction": float(np.mean(shared)),
        }
    return out


def pair_distances(team: TeamSeries, radii=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, the smallest centre-to-centre distance of the team at t, and the pair's indices into
    ``team.agents``) from the recorded poses, at the leader's instants; with ``radii`` (one per
    robot, m), the smallest distance between bodies (centres minus r_i + r_j) instead."""
    t = team.agents[team.leader].t
    xy = np.stack([_at(a.t, a.pose[:, :2], t, robot) for robot, a in team.agents.items()], axis=1)
    i, j = np.triu_indices(xy.shape[1], 1)
    d = np.hypot(*(xy[:, i] - xy[:, j]).transpose(2, 0, 1))
    if radii is not None:
        d = d - (np.asarray(radii)[i] + np.asarray(radii)[j])
    closest = np.argmin(d, axis=1)
    return t, d[np.arange(len(t)), closest], i[closest], j[closest]


def recorded_contacts(team: TeamSeries, footprint: float, footprints: dict[str, float] | None = None) -> dict:
    """The closest approach from the recorded poses (robots outside cmas: no simulator counts);
    ``footprints`` by robot (a team of different robots): contacts at (f_i + f_j) / 2, and the
    closest bodies as the simulator reports them (``min_gap``)."""
    t, d, i, j = pair_distances(team)
    k = int(np.argmin(d))
    robots = list(team.agents)
    out = {
        "source": "recorded states",
        "footprint": footprint,
        "min_distance": float(d[k]),
        "min_distance_time": float(t[k]),
        "min_distance_pair": [robots[int(i[k])], robots[int(j[k])]],
        "closer_than_footprint_steps": int(np.count_nonzero(d < footprint)),
    }
    if footprints:
        each = np.array([footprints.get(robot, footprint) for robot in robots])
        _, gaps, gi, gj = pair_distances(team, each / 2)
        g = int(np.argmin(gaps))
        out |= {
            "footprint": each.tolist(),
            "closer_than_footprint_steps": int(np.count_nonzero(gaps < 0)),
            "min_gap": float(gaps[g]),
            "min_gap_time": float(t[g]),
            "min_gap_pair": [robots[int(gi[g])], robots[int(gj[g])]],
        }
    return out


def safety_metrics(
    team: TeamSeries, stats: dict[str, dict], safety, footprints: dict[str, float] | None = None, recorded=False
) -> dict:
    """The simulator's contacts (or, ``recorded``: robots outside cmas, no simulator, the closest
    approach of the recorded states) and each agent's filter activity; ``safety``: the run's filter
    (None: none). In a team of different robots the limit held is the clearance between bodies,
    min_distance - footprint."""
    out: dict = {}
    min_distance = None if safety is None else safety.min_distance
    contacts = stats.get("simulator", {}).get("contacts")
    if not contacts and recorded and len(team.agents) > 1:
        contacts = recorded_contacts(team, DEFAULT_FOOTPRINT if safety is None else safety.footprint, footprints)
    if contacts:
        out.update(contacts)
        if min_distance is not None and "min_gap" in contacts:  # robots of different sizes: their bodies
            out["min_distance_limit"] = min_distance
            out["min_gap_limit"] = min_distance - safety.footprint
            gap = contacts["min_gap"]
            out["limit_held"] = gap is not None and gap >= out["min_gap_limit"] - 1e-9
        elif min_distance is not None:
            out["min_distance_limit"] = min_distance
            closest = contacts.get("min_distance")
            out["limit_held"] = closest is not None and closest >= min_distance - 1e-9
    filters = {name: node["safety"] for name, node in stats.items() if isinstance(node, dict) and "safety" in node}
    if filters:
        out["filters"] = filters
        out["largest_change"] = max(f["largest_change"] for f in filters.values())
        out["changed_fraction"] = max(f["changed_fraction"] for f in filters.values())
        out["infeasible_steps"] = int(sum(f["infeasible"] for f in filters.values()))
    return out
