"""What every figure of cmas shares: the figure, its atomic PNG, the robots' colours, styles and
labels (matplotlib without pyplot: ``Figure`` and the Agg canvas, no display, no global state)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cmas_common.atomic import atomic_output
from cmas_tools.analysis.team_series import TeamSeries

DPI = 100
REFERENCE_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.2}


def figure(rows: int = 1, cols: int = 1, size=(7.0, 5.0), **kwargs):
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, **kwargs)
    return fig, axes


def save_figure(fig, path: Path) -> Path:
    """Save ``fig`` as a PNG at ``path``, atomically."""
    with atomic_output(path, "wb") as stream:
        fig.savefig(stream, format="png", dpi=DPI)
    return Path(path)


def robot_colors(team: TeamSeries) -> dict[str, str]:
    palette = [
        "tab:red",
        "tab:blue",
        "tab:green",
        "tab:orange",
        "tab:purple",
        "tab:brown",
        "tab:pink",
        "tab:olive",
        "tab:cyan",
        "tab:gray",
    ]
    return {robot: palette[k % len(palette)] for k, robot in enumerate(team.agents)}


def robot_styles(team: TeamSeries) -> dict[str, str]:
    """Line styles that keep robots with identical series (followers of one parent) visible."""
    styles = ["-", "--", "-.", ":"]
    return {
        robot: "-" if robot == team.leader else styles[k % len(styles)] for k, robot in enumerate(team.followers)
    } | {team.leader: "-"}


def label(robot: str) -> str:
    return robot.replace("_", " ")


def mark_ends(ax, xy: np.ndarray, color: str) -> None:
    ax.plot(xy[0, 0], xy[0, 1], "o", color=color, markersize=5)
    ax.plot(xy[-1, 0], xy[-1, 1], "^", color=color, markersize=6)
