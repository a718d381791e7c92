"""Figures of a sweep's tidy table: each figure against the first swept field (ROS-free)."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cmas_tools.analysis.plotting import figure, save_figure

__all__ = ["figure_columns", "write_figures"]

MAX_LINES = 10  # curves per figure (one per combination of the other swept fields)

#: the table's columns drawn (the table holds every figure of metrics.json)
HEADLINE = (
    "leader.rms_x",
    "leader.rms_y",
    "leader.settling_time",
    "consensus.max_abs_final_speed_error",
    "consensus.max_abs_final_heading_error",
    "consensus.max_abs_heading_lag",
    "consensus.speed_settling_time",
    "consensus.heading_settling_time",
)


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def figure_columns(rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> list[str]:
    """The :data:`HEADLINE` columns with a number in some row (a swept field is an axis, not a figure)."""
    return [c for c in HEADLINE if c not in parameters and any(_number(r.get(c)) is not None for r in rows)]


def write_figures(spec, rows: Sequence[Mapping[str, Any]], folder: Path) -> list[Path]:
    """One PNG per :data:`HEADLINE` column against the sweep's first numeric field: a curve per
    combination of the other fields (offline), the ROS-path points as black crosses; the folder's
    other PNGs are removed. Returns the files."""
    for stale in folder.glob("*.png") if folder.is_dir() else []:  # the folder shows this table only
        stale.unlink()
    axis = next((p for p in spec.parameters if any(_number(r.get(p)) is not None for r in rows)), None)
    if axis is None:
        return []
    others = [p for p in spec.parameters if p != axis]
    written = []
    for column in figure_columns(rows, spec.parameters):
        fig, axes = figure()
        ax = axes[0][0]
        curves: dict[tuple, list[tuple[float, float]]] = {}
        for row in rows:
            x, y = _number(row.get(axis)), _number(row.get(column))
            if x is None or y is None:
                continue
            if row["path"] == "ros":
                ax.plot(x, y, "kx", markersize=9, label="ROS path" if "ROS path" not in _labels(ax) else None)
            else:
                curves.setdefault(tuple(row.get(p) for p in others), []).append((x, y))
        for key, points in list(curves.items())[:MAX_LINES]:
            points.sort()
            label = ", ".join(f"{p}={v}" for p, v in zip(others, key)) or "offline"
            ax.plot([p[0] for p in points], [p[1] for p in points], "o-", markersize=3, label=label)
        ax.set_xlabel(axis)
        ax.set_ylabel(column)
        ax.grid(True, alpha=0.3)
        if len(curves) > MAX_LINES:
            ax.set_title(f"first {MAX_LINES} of {len(curves)} combinations of {', '.join(others)}", fontsize=8)
        ax.legend(fontsize=7)
        written.append(save_figure(fig, folder / f"{re.sub(r'[^A-Za-z0-9_.-]', '_', column)}.png"))
    return written


def _labels(ax) -> list[str]:
    return [line.get_label() for line in ax.get_lines()]
