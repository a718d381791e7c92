"""Figures and a Markdown summary of one run, from its series (ROS-free: numpy and matplotlib).

The figures follow the paper's Section 6:

- ``fig5_leader_path.png``: the leader's path in the plane, the reference dashed (Fig. 5);
- ``fig6_leader_states.png``: x, y, v and omega of the leader against time, references dashed (Fig. 6);
- ``fig7_paths.png``: every robot's path, the reference dashed (Fig. 7);
- ``fig8_consensus.png``: every robot's speed and heading converging (Fig. 8);

and two the paper does not draw: ``tracking_error.png`` (the leader's world-frame and body-frame
errors and heading error against time) and ``consensus_error.png`` (each follower's speed and
heading minus the leader's, with the steady lag the graph predicts).

matplotlib is used without pyplot (``Figure`` + the Agg canvas): no display, no global state.
Every file is written to a temporary name in the output folder, then renamed.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import numpy as np

from cmas_tools.analysis.ground_truth import simulator_lines
from cmas_tools.analysis.plotting import (
    REFERENCE_STYLE,
    figure,
    label,
    mark_ends,
    robot_colors,
    robot_styles,
    save_figure,
)
from cmas_tools.analysis.run_status import count_lines, pace_line
from cmas_tools.analysis.team_figures import TEAM_FIGURES, team_markdown
from cmas_tools.analysis.team_series import TeamSeries, consensus_errors, leader_errors

FIGURES = {
    "fig5_leader_path": "Fig. 5: leader path and reference",
    "fig6_leader_states": "Fig. 6: leader x, y, v, omega against time",
    "fig7_paths": "Fig. 7: paths of all robots",
    "fig8_consensus": "Fig. 8: speeds and headings converging",
    "tracking_error": "leader tracking errors against time",
    "consensus_error": "followers' consensus errors against time",
}


def fig_leader_path(team: TeamSeries, title: str = ""):
    fig, axes = figure(size=(6.0, 6.0))
    ax = axes[0, 0]
    leader = team.agents[team.leader]
    ref = team.tracking.reference
    ax.plot(ref[:, 0], ref[:, 1], label="reference", **REFERENCE_STYLE)
    ax.plot(leader.pose[:, 0], leader.pose[:, 1], color="tab:red", linewidth=1.6, label="leader")
    mark_ends(ax, leader.pose, "tab:red")
    ax.plot(ref[0, 0], ref[0, 1], "o", color="black", markersize=4)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", title="o start, ^ end", title_fontsize="small")
    ax.set_title(title or f"Leader path ({team.tracking.controller} controller)")
    return fig


def fig_leader_states(team: TeamSeries, title: str = ""):
    fig, axes = figure(4, 1, size=(7.5, 8.0), sharex=True)
    tr = team.tracking
    err = leader_errors(team)
    rows = [
        ("x (m)", err.pose[:, 0], tr.reference[:, 0], "x_r"),
        ("y (m)", err.pose[:, 1], tr.reference[:, 1], "y_r"),
        ("v (m/s)", tr.command[:, 0], tr.reference[:, 3], "v_r"),
        ("ω (rad/s)", tr.command[:, 1], tr.reference[:, 4], "ω_r"),
    ]
    for ax, (name, actual, reference, ref_name) in zip(axes[:, 0], rows):
        ax.plot(tr.t, reference, label=f"reference {ref_name}", **REFERENCE_STYLE)
        ax.plot(tr.t, actual, color="tab:red", linewidth=1.2, label="leader" if "m)" in name else "command sent")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small", framealpha=0.8)
    axes[-1, 0].set_xlabel("t (s, simulated)")
    axes[0, 0].set_title(title or f"Leader states and commands ({tr.controller} controller)")
    return fig


def fig_paths(team: TeamSeries, title: str = ""):
    fig, axes = figure(size=(7.0, 6.5))
    ax = axes[0, 0]
    colors, styles = robot_colors(team), robot_styles(team)
    ref = team.tracking.reference
    ax.plot(ref[:, 0], ref[:, 1], label="leader reference", **REFERENCE_STYLE)
    for robot, series in team.agents.items():
        ok = np.all(np.isfinite(series.pose[:, :2]), axis=1)
        ax.plot(
            series.pose[ok, 0],
            series.pose[ok, 1],
            color=colors[robot],
            linestyle=styles[robot],
            linewidth=1.4,
            label=label(robot),
        )
        if ok.any():
            mark_ends(ax, series.pose[ok], colors[robot])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small", title="o start, ^ end", title_fontsize="small")
    ax.set_title(title or "Paths of all robots")
    return fig


def fig_consensus(team: TeamSeries, title: str = ""):
    fig, axes = figure(2, 1, size=(7.5, 6.5), sharex=True)
    colors, styles = robot_colors(team), robot_styles(team)
    for robot, series in team.agents.items():
        style = {
            "color": colors[robot],
            "linestyle": styles[robot],
            "linewidth": 2.0 if robot == team.leader else 1.3,
            "label": label(robot),
        }
        axes[0, 0].plot(series.t, series.consensus[:, 1], **style)
        axes[1, 0].plot(series.t, series.consensus[:, 0], **style)
    axes[0, 0].set_ylabel("speed v_i (m/s)")
    axes[1, 0].set_ylabel("heading φ_i (rad, unwrapped)")
    axes[1, 0].set_xlabel("t (s, simulated)")
    for ax in axes[:, 0]:
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize="small", ncol=2)
    leader_speed = team.agents[team.leader].consensus[:, 1]
    _zoom_to_bulk(axes[0, 0], np.concatenate([s.consensus[:, 1] for s in team.agents.values()]), leader_speed)
    axes[0, 0].set_title(title or "Consensus: speeds and headings of all robots")
    return fig


def _zoom_to_bulk(ax, values: np.ndarray, anchor: np.ndarray) -> None:
    """Keep start-up spikes (a high-gain leader's metres per second) from flattening the plot:
    limit the axis to the 1st..99th percentile band plus the anchor signal's late values, and say so."""
    values = values[np.isfinite(values)]
    if values.size < 10:
        return
    lo, hi = np.percentile(values, [1, 99])
    late = anchor[len(anchor) // 2 :]
    lo, hi = min(lo, float(np.min(late)), 0.0), max(hi, float(np.max(late)), 0.0)
    full_lo, full_hi = float(values.min()), float(values.max())
    span = hi - lo
    if span <= 0 or (full_hi - full_lo) < 3 * span:
        return
    ax.set_ylim(lo - 0.1 * span, hi + 0.1 * span)
    ax.text(
        0.01,
        0.97,
        f"axis clipped to the bulk of the data; full range [{full_lo:.3g}, {full_hi:.3g}]",
        transform=ax.transAxes,
        fontsize="x-small",
        color="dimgray",
        va="top",
        bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8},
    )


def fig_tracking_error(team: TeamSeries, title: str = ""):
    fig, axes = figure(3, 1, size=(7.5, 7.5), sharex=True)
    err = leader_errors(team)
    axes[0, 0].plot(err.t, err.world[:, 0], color="tab:blue", label="x_r − x")
    axes[0, 0].plot(err.t, err.world[:, 1], color="tab:orange", label="y_r − y")
    axes[0, 0].set_ylabel("world error (m)")
    axes[1, 0].plot(err.t, err.body[:, 0], color="tab:blue", label="e_x (forward)")
    axes[1, 0].plot(err.t, err.body[:, 1], color="tab:orange", label="e_y (left)")
    axes[1, 0].set_ylabel("body error (m)")
    axes[2, 0].plot(err.t, err.heading, color="tab:green", label="φ_r − φ (wrapped)")
    axes[2, 0].set_ylabel("heading error (rad)")
    axes[2, 0].set_xlabel("t (s, simulated)")
    for ax in axes[:, 0]:
        ax.axhline(0.0, color="black", linewidth=0.6)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small", framealpha=0.8)
    axes[0, 0].set_title(title or f"Leader tracking errors ({team.tracking.controller} controller)")
    return fig


def fig_consensus_error(team: TeamSeries, predicted_lag: dict[str, float] | None = None, title: str = ""):
    fig, axes = figure(2, 1, size=(7.5, 6.5), sharex=True)
    colors, styles = robot_colors(team), robot_styles(team)
    for fid in team.followers:
        gap = consensus_errors(team, fid)
        style = {"color": colors[fid], "linestyle": styles[fid], "linewidth": 1.3, "label": label(fid)}
        axes[0, 0].plot(gap.t, gap.speed, **style)
        axes[1, 0].plot(gap.t, gap.heading, **style)
        if predicted_lag and fid in predicted_lag:
            axes[1, 0].axhline(predicted_lag[fid], color=colors[fid], linestyle=(0, (1, 3)), linewidth=0.9)
    axes[0, 0].set_ylabel("v_i − v_0 (m/s)")
    axes[1, 0].set_ylabel("φ_i − φ_0 (rad)")
    axes[1, 0].set_xlabel("t (s, simulated)")
    for ax in axes[:, 0]:
        ax.axhline(0.0, color="black", linewidth=0.6)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize="small", ncol=2)
    speeds = (
        np.concatenate([consensus_errors(team, f).speed for f in team.followers]) if team.followers else np.zeros(0)
    )
    _zoom_to_bulk(axes[0, 0], speeds, np.zeros(2))
    note = " (dotted: lag the graph predicts)" if predicted_lag else ""
    axes[0, 0].set_title(title or f"Followers minus leader{note}")
    return fig


def write_figures(
    team: TeamSeries, out: Path, predicted_lag: dict[str, float] | None = None, title_suffix: str = ""
) -> dict[str, Path]:
    """Every figure of :data:`FIGURES` as ``<out>/<name>.png``; returns name -> path."""

    matplotlib.use("Agg", force=False)
    out = Path(out)
    makers = {
        "fig5_leader_path": lambda: fig_leader_path(team),
        "fig6_leader_states": lambda: fig_leader_states(team),
        "fig7_paths": lambda: fig_paths(team),
        "fig8_consensus": lambda: fig_consensus(team),
        "tracking_error": lambda: fig_tracking_error(team),
        "consensus_error": lambda: fig_consensus_error(team, predicted_lag),
    }
    written = {}
    for name, make in makers.items():
        fig = make()
        if title_suffix:
            fig.suptitle(title_suffix, fontsize="small")
        written[name] = save_figure(fig, out / f"{name}.png")
    return written


# -- Markdown ---------------------------------------------------------------------------------
def _fmt(value, digits: int = 4, unit: str = "") -> str:
    if value is None:
        return "never"
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    text = f"{value:.{digits}f}" if isinstance(value, float) else str(value)
    return f"{text} {unit}".strip()


_STATUS_MEANING = {
    "complete": "the mission ran to its end and nothing made its result differ from the nominal one",
    "recovered": "the mission ran to its end; an agent died during it, was restarted and rejoined consensus "
    "(see the faults), and nothing else made its result differ",
    "degraded": "the mission ran to its end, but its result may not be the nominal one",
    "interrupted": "stopped by a signal before the end of the mission",
    "stopped": "stopped by the team-wide stop (/cmas/stop) before the end of the mission: every agent sent its "
    "robot a zero command and decided nothing more",
    "contaminated": "a publisher that is not the run's own appeared on one of its topics",
    "failed": "a node died, or the run could not start or be measured",
    "unknown": "no statistics of the run's nodes beside the bag: what they sent cannot be checked",
}


def status_markdown(metrics: dict) -> list[str]:
    """The ``## Status`` section: the run's status, why, and its health counts."""
    status = metrics.get("status", "unknown")
    health = metrics.get("health")
    lines = ["", "## Status", "", f"**{status}**: {_STATUS_MEANING.get(status, status)}."]
    if not health:
        return lines
    lines += ["", "**pace**: " + pace_line(health).removeprefix("pace: ")]
    if health["reasons"]:
        lines += [""] + [f"- {reason}" for reason in health["reasons"]]
    lines += ["", "| count | value |", "|---|---|"]
    lines += ["| {} | {} |".format(*line.split(": ", 1)) for line in count_lines(health)]
    return lines


def network_markdown(metrics: dict) -> list[str]:
    """The ``## Network`` section: what each edge's channel did (a run with a ``network:`` section)."""
    edges = (metrics.get("network") or {}).get("edges") or {}
    if not edges:
        return []
    lines = [
        "",
        "## Network (per edge, as the receiving follower's inbound layer counted)",
        "",
        "| edge | offered | delivered | dropped | lost (%) | duplicated | delay p50 (s) | delay p99 (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, e in edges.items():
        lost = e.get("loss_fraction")
        lines.append(
            f"| {name.replace('->', ' → ')} | {e['offered']} | {e['delivered']} | {e['dropped']} | "
            f"{'n/a' if lost is None else f'{100 * lost:.1f}'} | {e.get('duplicated', 0)} | "
            f"{_fmt(e.get('delay_p50'), 3)} | {_fmt(e.get('delay_p99'), 3)} |"
        )
    return lines


def summary_markdown(metrics: dict, figures: dict[str, Path], source: str) -> str:
    """A short Markdown summary of ``metrics`` with links to ``figures`` (relative names)."""
    lead = metrics["leader"]
    lines = [
        f"# Run report: {source}",
        "",
        f"Duration {metrics['duration']:.2f} s (simulated); leader controller `{lead.get('controller', '?')}`; "
        f"{metrics.get('recording', {}).get('messages', 0)} messages in the bag.",
    ]
    if metrics.get("truncated"):
        lines += ["", f"**Truncated bag**: {metrics['truncated']}; the figures cover what could be read."]
    lines += status_markdown(metrics)
    lines += [
        "",
        "## Leader tracking",
        "",
        "| figure | value | paper (Section 6) |",
        "|---|---|---|",
        f"| RMS x, whole run | {_fmt(lead['rms_x'], unit='m')} | 0.0145 m |",
        f"| RMS y, whole run | {_fmt(lead['rms_y'], unit='m')} | 0.0261 m |",
        f"| RMS x, second half | {_fmt(lead['rms_x_second_half'], unit='m')} | |",
        f"| RMS y, second half | {_fmt(lead['rms_y_second_half'], unit='m')} | |",
        f"| RMS heading error | {_fmt(lead['rms_heading'], unit='rad')} | |",
        f"| settling time, position error < {lead['settle_threshold']:g} m | {_fmt(lead['settling_time'], 2, 's')} | |",
        f"| settling time x / y | {_fmt(lead['settling_time_x'], 2, 's')} / {_fmt(lead['settling_time_y'], 2, 's')} | |",
        f"| final position error | {_fmt(lead['final_position_error'], unit='m')} | |",
        f"| peak &#124;v&#124; / &#124;ω&#124; | {_fmt(lead['peak_v'], 3, 'm/s')} / {_fmt(lead['peak_omega'], 3, 'rad/s')} | |",
        f"| control energy ∫(v²+ω²)dt | {_fmt(lead['control_energy'], 3)} | |",
        f"| steps with ζ outside the synthesis box | {100 * lead['zeta_clipped_fraction']:.1f} % | |",
        "",
        "## Followers (consensus against the leader)",
        "",
        "On a circle the headings do not meet: each follower settles to a constant lag behind the leader "
        '(errata, "Followers"); the settling time of the heading is measured to that lag.',
        "",
        "| follower | final speed error (m/s) | speed settles (s) | final heading error (rad) | steady lag (rad) "
        "| predicted lag (rad) | heading settles (s) | offset start → end (m) | peak &#124;v&#124; (m/s) | energy |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for fid, f in metrics["followers"].items():
        lines.append(
            f"| {fid} | {f['final_speed_error']:+.4f} | {_fmt(f['speed_settling_time'], 2)} | "
            f"{f['final_heading_error']:+.4f} | {f['heading_lag']:+.4f} | {_fmt(f.get('predicted_heading_lag'), 4)} | "
            f"{_fmt(f['heading_settling_time'], 2)} | {f['initial_distance']:.3f} → {f['final_distance']:.3f} | "
            f"{f['peak_v']:.3f} | {f['control_energy']:.3f} |"
        )
    latency = metrics.get("latency") or {}
    if latency:
        lines += [
            "",
            "## Odometry-to-command latency (wall clock)",
            "",
            "| robot | p50 (ms) | p99 (ms) | max (ms) |",
            "|---|---|---|---|",
        ]
        lines += [f"| {r} | {v['p50_ms']:.2f} | {v['p99_ms']:.2f} | {v['max_ms']:.2f} |" for r, v in latency.items()]
    lines += network_markdown(metrics)
    simulator = simulator_lines(metrics)
    if simulator:
        lines += ["", "## Simulator", ""] + [f"- {line}" for line in simulator]
    lines += team_markdown(metrics)
    lost = metrics.get("recording", {}).get("lost")
    if lost:
        lines += ["", f"**Messages lost in recording**: {lost}"]
    unsent = metrics.get("recording", {}).get("unsent")
    if unsent:
        lines += ["", f"**Messages recorded but not sent by the run's nodes**: {unsent}"]
    lines += ["", "## Figures", ""]
    named = FIGURES | TEAM_FIGURES
    lines += [f"- {named.get(name, name)}: ![{name}]({Path(path).name})" for name, path in figures.items()]
    return "\n".join(lines) + "\n"
