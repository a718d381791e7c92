"""The team's figures and its part of a run's summary: formation and safety (ROS-free).

Drawn for a run that has them (``metrics.json`` ``formation``, ``safety`` with its filters):

- ``formation_snapshots.png``: every robot's path and the obstacles, with the team drawn at four
  instants (filled markers) and, with a formation, each follower's place at those instants (hollow),
  joined to the leader;
- ``team_distance.png``: the smallest distance between two robots' centres against time (from the
  recorded poses), with ``safety.min_distance`` and the footprint;
- ``formation_error.png``: each follower's distance to its place against time (log scale);
- ``filter_activity.png``: per robot the fraction of steps its safety filter changed the command,
  and its largest change.
"""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Circle

from cmas_follower.formation import place_reference
from cmas_tools.analysis.plotting import figure, label, robot_colors, save_figure
from cmas_tools.analysis.team_formation import formation_errors, pair_distances
from cmas_tools.analysis.team_series import TeamSeries, _at

__all__ = ["TEAM_FIGURES", "team_markdown", "write_team_figures"]

TEAM_FIGURES = {
    "formation_snapshots": "the team at four instants, with its places",
    "team_distance": "the smallest distance between two robots against time",
    "formation_error": "each follower's distance to its place against time",
    "filter_activity": "how often each robot's safety filter changed its command",
}


def fig_snapshots(team: TeamSeries, places: dict[str, tuple[float, float]], obstacles=()):
    fig, axes = figure(size=(7.0, 6.5))
    ax = axes[0, 0]
    for x, y, r in obstacles:
        ax.add_patch(Circle((x, y), r, color="grey", alpha=0.5))
    colors = robot_colors(team)
    leader = team.agents[team.leader]
    instants = np.linspace(leader.t[0], leader.t[-1], 4)
    for robot, series in team.agents.items():
        ax.plot(series.pose[:, 0], series.pose[:, 1], color=colors[robot], linewidth=0.8, alpha=0.6, label=label(robot))
    lead_pose = _at(leader.t, leader.pose, instants, team.leader)
    lead_cmd = _at(leader.t, leader.command, instants, team.leader)
    for k, t in enumerate(instants):
        for robot, series in team.agents.items():
            x, y, _ = _at(series.t, series.pose, np.array([t]), robot)[0]
            ax.plot(x, y, "o", color=colors[robot], markersize=6)
            if robot in places:
                px, py, *_ = place_reference((*lead_pose[k], *lead_cmd[k]), places[robot])
                ax.plot(px, py, "o", markerfacecolor="none", markeredgecolor=colors[robot], markersize=9)
                ax.plot([lead_pose[k][0], px], [lead_pose[k][1], py], color="grey", linewidth=0.5)
        ax.annotate(f"{t:.0f} s", lead_pose[k][:2], textcoords="offset points", xytext=(6, 6), fontsize="small")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small", title="filled: robots, hollow: places", title_fontsize="small")
    ax.set_title("The team at four instants")
    return fig


def fig_distance(team: TeamSeries, safety: dict):
    fig, axes = figure(size=(7.5, 4.0))
    ax = axes[0, 0]
    t, d, _, _ = pair_distances(team)
    ax.plot(t, d, color="tab:blue", label="closest pair (recorded poses)")
    if safety.get("min_distance_limit") is not None:
        ax.axhline(safety["min_distance_limit"], color="tab:red", linestyle="--", label="safety.min_distance")
    footprint = safety.get("footprint", 0.0)
    if isinstance(footprint, list):  # robots of different sizes: the two smallest touch first
        smallest = sorted(footprint)[:2]
        ax.axhline(sum(smallest) / 2, color="black", linestyle=":", label="the two smallest robots' contact")
    else:
        ax.axhline(footprint, color="black", linestyle=":", label="footprint (contact)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    ax.set_title("Smallest distance between two robots")
    return fig


def fig_formation_error(team: TeamSeries, places: dict[str, tuple[float, float]]):
    fig, axes = figure(size=(7.5, 4.0))
    ax = axes[0, 0]
    colors = robot_colors(team)
    for follower, place in places.items():
        t, distance, _ = formation_errors(team, follower, place)
        ax.semilogy(t, np.maximum(distance, 1e-9), color=colors[follower], label=label(follower))
    ax.axhline(0.05, color="black", linestyle="--", linewidth=0.8, label="5 cm")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance to its place (m)")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(loc="best", fontsize="small")
    ax.set_title("Formation error")
    return fig


def fig_filter_activity(team: TeamSeries, filters: dict[str, dict]):
    fig, axes = figure(1, 2, size=(9.0, 3.8))
    colors = robot_colors(team)
    robots = list(filters)
    shown = [colors.get(r, "grey") for r in robots]
    axes[0, 0].bar(robots, [100 * filters[r]["changed_fraction"] for r in robots], color=shown)
    axes[0, 0].set_ylabel("steps changed (%)")
    axes[0, 1].bar(robots, [filters[r]["largest_change"] for r in robots], color=shown)
    axes[0, 1].set_ylabel("largest change |W (u - u_nom)|")
    for ax in axes[0]:
        ax.tick_params(axis="x", labelrotation=45, labelsize="small")
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle("Safety filter activity")
    return fig


def write_team_figures(team: TeamSeries, metrics: dict, out) -> dict:
    """The figures of :data:`TEAM_FIGURES` the run has; name -> path."""
    places = {f: tuple(v["place"]) for f, v in metrics.get("formation", {}).items()}
    safety = metrics.get("safety", {})
    makers = {}
    if places or safety.get("filters"):
        makers["formation_snapshots"] = lambda: fig_snapshots(team, places, safety.get("obstacles", ()))
    if safety.get("filters"):
        makers["team_distance"] = lambda: fig_distance(team, safety)
        makers["filter_activity"] = lambda: fig_filter_activity(team, safety["filters"])
    if places:
        makers["formation_error"] = lambda: fig_formation_error(team, places)
    return {name: save_figure(make(), out / f"{name}.png") for name, make in makers.items()}


def team_markdown(metrics: dict) -> list[str]:
    """The ``## Formation`` and ``## Safety`` sections (each where the run has it)."""
    lines: list[str] = []
    formation = metrics.get("formation")
    if formation:
        lines += [
            "",
            "## Formation",
            "",
            "| follower | place (m) | within 5 cm from (s) | RMS, 2nd half (m) | final (m) | heading error, 2nd half (rad) |",
            "|---|---|---|---|---|---|",
        ]
        for fid, f in formation.items():
            settle = "never" if f["settling_time"] is None else f"{f['settling_time']:.2f}"
            lines.append(
                f"| {fid} | ({f['place'][0]:g}, {f['place'][1]:g}) | {settle} | {f['rms_error_second_half']:.2e} | "
                f"{f['final_error']:.2e} | {f['mean_abs_heading_error_second_half']:.2e} |"
            )
    estimates = metrics.get("estimates")
    if estimates:
        worst = max(e["rms_position_error_second_half"] for e in estimates.values())
        lines += ["", f"Leader estimates shared by {len(estimates)} followers; worst RMS position error {worst:.2e} m."]
    safety = metrics.get("safety")
    if safety and safety.get("min_distance") is not None:
        pair = " and ".join(safety.get("min_distance_pair") or [])
        mixed = isinstance(safety.get("footprint"), list)
        if "collisions" in safety:
            touching = "(f_i + f_j) / 2" if mixed else f"the footprint {safety['footprint']:g} m"
            counted = (
                f"{safety['collisions']} collisions (centres closer than {touching}, "
                f"the simulator's true poses), {safety['obstacle_collisions']} with obstacles."
            )
        else:
            counted = (
                f"from the recorded states (no simulator): {safety['closer_than_footprint_steps']} instants with "
                f"centres closer than the footprint {safety['footprint']:g} m."
            )
        lines += [
            "",
            "## Safety",
            "",
            f"Closest approach {safety['min_distance']:.3f} m ({pair}, at {safety['min_distance_time']:.2f} s); {counted}",
        ]
        if "min_gap_limit" in safety:
            gap_pair = " and ".join(safety.get("min_gap_pair") or [])
            lines.append(
                f"Robots of different sizes: the closest bodies were {safety['min_gap']:.3f} m apart ({gap_pair}, at "
                f"{safety['min_gap_time']:.2f} s), against the clearance {safety['min_gap_limit']:g} m the filter keeps."
            )
        if "min_distance_limit" in safety:
            held = "held" if safety["limit_held"] else "**not held**"
            limit = "clearance" if "min_gap_limit" in safety else "limit"
            value = safety.get("min_gap_limit", safety["min_distance_limit"])
            lines.append(
                f"The filter's {limit} of {value:g} m was {held}; it changed the command on up to "
                f"{100 * safety['changed_fraction']:.1f} % of a robot's steps (largest change {safety['largest_change']:.3f}), "
                f"{safety['infeasible_steps']} steps without a command meeting every barrier."
            )
    return lines
