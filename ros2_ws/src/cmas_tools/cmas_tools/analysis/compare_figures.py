"""The figures of ``cmas compare``: the leader paths and errors of its runs, the RMS-effort front."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.ticker import LogFormatterSciNotation

from cmas_tools.analysis.front import COLORS, EFFORTS, FrontPoint, two_d_front
from cmas_tools.analysis.plotting import REFERENCE_STYLE, figure, save_figure
from cmas_tools.analysis.run_metrics import read_team
from cmas_tools.analysis.team_series import leader_errors
from cmas_tools.bag.reader import open_bag

ERROR_FLOOR_M = 1e-6  # the overlay's log axis stops here (errors below it are drawn at it)


def write_overlay(results: dict, out: Path, scenario_name: str) -> Path | None:
    """Leader paths of every run over the reference, and the position error norm against time."""

    teams = {}
    for name, result in results.items():
        if "metrics" in result:
            teams[name] = read_team(open_bag(result["bag"]))
    if not teams:
        return None
    fig, axes = figure(1, 2, size=(12.0, 5.2))
    path_ax, err_ax = axes[0, 0], axes[0, 1]
    colors = ["tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown"]
    reference = next(iter(teams.values())).tracking.reference
    path_ax.plot(reference[:, 0], reference[:, 1], label="reference", **REFERENCE_STYLE)
    for k, (name, team) in enumerate(teams.items()):
        err = leader_errors(team)
        color = colors[k % len(colors)]
        path_ax.plot(err.pose[:, 0], err.pose[:, 1], color=color, linewidth=1.3, label=name)
        path_ax.plot(err.pose[0, 0], err.pose[0, 1], "o", color=color, markersize=5)
        norm = np.hypot(err.world[:, 0], err.world[:, 1])
        err_ax.semilogy(err.t, np.maximum(norm, ERROR_FLOOR_M), color=color, linewidth=1.2, label=name)
    path_ax.set_xlabel("x (m)")
    path_ax.set_ylabel("y (m)")
    path_ax.set_aspect("equal", adjustable="datalim")
    path_ax.grid(True, alpha=0.3)
    path_ax.legend(loc="best", fontsize="small")
    path_ax.set_title(f"Leader paths ({scenario_name})")
    err_ax.axhline(0.05, color="gray", linestyle=":", linewidth=1.0, label="5 cm")
    err_ax.set_xlabel("t (s, simulated)")
    err_ax.set_ylabel("position error ‖(x_r − x, y_r − y)‖ (m)")
    err_ax.grid(True, which="both", alpha=0.3)
    err_ax.legend(loc="upper right", fontsize="small")
    err_ax.set_title(f"Leader position error (drawn down to {ERROR_FLOOR_M * 1e6:g} µm)")
    return save_figure(fig, out / "compare_overlay.png")


class _PlainLogFormatter(LogFormatterSciNotation):
    """matplotlib's choice of which log ticks to label, each label a plain 3-digit number."""

    def __call__(self, x, pos=None):
        return f"{x:.3g}" if super().__call__(x, pos) else ""


def front_figure(points: list[FrontPoint], title: str, path: Path) -> Path:
    """RMS against each effort measure (log-log), one colour per family; filled markers are the
    non-dominated designs, the grey staircase each panel's two-dimensional front."""
    fig, axes = figure(1, 3, size=(15.0, 4.8))
    floor = 1e-6
    for ax, (effort, (label, unit)) in zip(axes[0], EFFORTS.items()):
        for family, color in COLORS.items():
            mine = [p for p in points if p.design.family == family]
            if not mine:
                continue
            labelled = False
            for flag, face in ((True, color), (False, "none")):
                sel = [p for p in mine if p.non_dominated == flag]
                if sel:
                    ax.scatter(
                        [getattr(p.evaluation, effort) for p in sel],
                        [max(p.evaluation.rms, floor) for p in sel],
                        facecolors=face,
                        edgecolors=color,
                        s=36,
                        label=None if labelled else family,
                    )
                    labelled = True
        front = two_d_front(points, effort)
        xs = [getattr(p.evaluation, effort) for p in front]
        ys = [max(p.evaluation.rms, floor) for p in front]
        ax.step(xs, ys, where="post", color="gray", linewidth=1.0, alpha=0.7)
        ax.set_xscale("log")
        ax.set_yscale("log")
        # plain numbers ("0.21", "4"): the default 2.1x10^-1 minor labels overlapped on a narrow range
        ax.xaxis.set_major_formatter(_PlainLogFormatter())
        ax.xaxis.set_minor_formatter(_PlainLogFormatter(labelOnlyBase=False))
        ax.set_xlabel(f"{label}" + (f" ({unit})" if unit else ""))
        ax.set_ylabel("time RMS of the position error (m)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize="small", title="filled: non-dominated", markerfirst=True)
    fig.suptitle(title)
    return save_figure(fig, path)
