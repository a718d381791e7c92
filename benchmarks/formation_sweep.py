"""Measurement (not a test): the formation protocol's delay and loss curves, offline.

Five followers (Fig. 4's graph, ``circle(5, spacing)``, Burger limits, the 2 m circle at 0.15 m/s
or slower: the outermost place at 0.85 v_max),
100 s from 0.3 m off their places, for every message loss in ``--loss`` and delay in ``--delay``
(every message the observer and the filter use), ``--seeds`` seeds each, with the safety filter
and the deadlock breaker; :func:`cmas_tools.analysis.formation_offline.sweep_point` per point. It
prints a Markdown table (the worst over the seeds), writes it beside the figure, and draws
docs/figures/formation_sweep.png (minimum distance, formation RMS, steady heading error and
filter activity against loss, one line per delay).

    .venv/bin/python benchmarks/formation_sweep.py [--loss 0 0.1 0.3 0.5] [--delay 0 0.1 0.2 0.4]
        [--seeds 2] [--duration 100] [--robots 5] [--spacing 0.6] [--out docs/figures/formation_sweep.png]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from cmas_tools.analysis.formation_offline import sweep_point

FIGURES = ("min_distance_m", "formation_rms_m", "heading_error_rad", "filter_active")
WORST = {"min_distance_m": min}  # everything else: the largest over the seeds


def measure(losses, delays, seeds, duration, robots, spacing=0.6) -> dict:
    """{(loss, delay): figures, the worst over the seeds}."""
    table = {}
    for loss in losses:
        for delay in delays:
            points = [
                sweep_point(
                    {
                        "loss": loss,
                        "delay": delay,
                        "seed": s,
                        "duration": duration,
                        "robots": robots,
                        "spacing": spacing,
                    }
                )
                for s in range(seeds)
            ]
            table[loss, delay] = {
                k: WORST.get(k, _nanmax)([p[k] for p in points]) for k in points[0]
            }  # fmt: skip
            print(f"loss {loss:.0%} delay {delay} s: {table[loss, delay]}", flush=True)
    return table


def _nanmax(values):
    finite = [v for v in values if not math.isnan(v)]
    return max(finite) if len(finite) == len(values) else math.nan


def markdown(table) -> str:
    lines = [
        "| loss | delay (s) | min distance (m) | collisions | RMS 2nd half (m) | to place (s) | heading (rad) "
        "| filter active | infeasible | circulating |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (loss, delay), f in table.items():
        lines.append(
            f"| {loss:.0%} | {delay:g} | {f['min_distance_m']:.3f} | {f['collisions']} | {f['formation_rms_m']:.1e} "
            f"| {f['time_to_place_s']:.1f} | {f['heading_error_rad']:.1e} | {f['filter_active']:.2%} "
            f"| {f['infeasible_steps']} | {f['circulating_steps']} |"
        )
    return "\n".join(lines)


def draw(table, losses, delays, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    titles = ("minimum distance (m)", "formation RMS, 2nd half (m)", "heading error, last quarter (rad)",
              "filter active (fraction of steps)")  # fmt: skip
    for ax, key, title in zip(axes, FIGURES, titles, strict=True):
        for delay in delays:
            ax.plot([100 * x for x in losses], [table[x, delay][key] for x in losses], "o-", label=f"delay {delay:g} s")
        ax.set_xlabel("message loss (%)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.3, color="k", ls="--", lw=1, label="min_distance")
    axes[2].axhline(0.01, color="k", ls="--", lw=1, label="target")
    axes[1].axhline(0.02, color="k", ls="--", lw=1, label="target")
    for ax in axes[1:3]:
        ax.set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.1, 0.3, 0.5])
    parser.add_argument("--delay", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.4])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--duration", type=float, default=100.0)
    parser.add_argument("--robots", type=int, default=5)
    parser.add_argument("--spacing", type=float, default=0.6, help="m between neighbouring places")
    parser.add_argument("--out", type=Path, default=Path("docs/figures/formation_sweep.png"))
    args = parser.parse_args()
    start = time.process_time()
    table = measure(args.loss, args.delay, args.seeds, args.duration, args.robots, args.spacing)
    text = markdown(table)
    print(text)
    print(f"CPU {time.process_time() - start:.0f} s")
    args.out.with_suffix(".md").write_text(text + "\n")
    draw(table, args.loss, args.delay, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
