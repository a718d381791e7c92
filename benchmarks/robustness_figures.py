"""The degradation curves of docs/robustness.md from the sweeps' results.csv files.

Each curve is a sweep of ``benchmarks/sweeps/<name>.yaml`` run into ``runs/sweeps/<name>``
(``scripts/cmas sweep benchmarks/sweeps/<name>.yaml --out runs/sweeps/<name> --workers 2 --ros
i,j,k``). This script draws, per curve, ``docs/figures/robustness_<name>.png``: the leader's RMS
error, the followers' worst final speed error, heading lag and final heading error, settling
times and the steps a follower stood still (unhealthy), against the swept value; the offline
points (one per seed) with their median and min-max band, the ROS-path points as black crosses,
and the theory where there is one (the heading lag of ``cmas_follower.delay_margin.ramp_lag``
for a message delay; the sampled margin of an odometry delay as a vertical line). It prints the
tables of the doc: per swept value the median [min, max] over the seeds, and offline against ROS
at the ROS-path points.

    .venv/bin/python benchmarks/robustness_figures.py [--runs runs/sweeps] [--out docs/figures] [NAME ...]

A curve whose sweep folder has no results.csv is skipped (named on stderr).
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cmas_common.fates import gilbert_elliott_stationary_loss
from cmas_follower.delay_margin import ramp_lag, sampled_spectral_radius
from cmas_tools.analysis.plotting import figure, save_figure
from cmas_tools.sweep import SweepSpec, load_sweep

REPO = Path(__file__).resolve().parents[1]
FOLLOWERS = tuple(f"follower_{k}" for k in range(1, 6))
Row = Mapping[str, str]


def number(row: Row, key: str) -> float:
    """A cell as a float (nan when empty, missing or not a number)."""
    try:
        return float(row.get(key, "") or "nan")
    except ValueError:
        return math.nan


def unhealthy(row: Row) -> float:
    """Control steps the followers stood still (a missing or stale source), summed over them."""
    return sum(number(row, f"followers.{f}.unhealthy_steps") for f in FOLLOWERS)


def bursty_loss(row: Row) -> float:
    """The stationary loss rate (%) of the row's Gilbert–Elliott channel."""
    keys = ("p_good_to_bad", "p_bad_to_good", "loss_in_good", "loss_in_bad")
    return 100.0 * float(gilbert_elliott_stationary_loss(*(number(row, f"network.default.loss.{k}") for k in keys)))


@dataclass(frozen=True)
class Curve:
    name: str
    title: str
    xlabel: str
    x: Callable[[Row], float]
    log: tuple[str, ...] = ()  # panels drawn on a log scale, by their label's second word ("heading")


CURVES = {
    c.name: c
    for c in (
        Curve(
            "message-delay",
            "fixed delay of every state message",
            "message delay on every edge [s]",
            lambda r: number(r, "network.default.delay.value"),
        ),
        Curve(
            "loss-bernoulli",
            "Bernoulli loss of every state message",
            "loss rate [%]",
            lambda r: 100.0 * number(r, "network.default.loss.p"),
        ),
        Curve("loss-bursty", "Gilbert–Elliott loss (bursts of 5 messages)", "stationary loss rate [%]", bursty_loss),
        Curve(
            "noise-position",
            "odometry position noise",
            "position noise std [m]",
            lambda r: number(r, "noise.position_std"),
        ),
        Curve(
            "noise-heading",
            "odometry heading noise",
            "heading noise std [rad]",
            lambda r: number(r, "noise.heading_std"),
        ),
        Curve(
            "odom-delay",
            "odometry delay of every follower (weights x10)",
            "odometry delay [s]",
            lambda r: number(r, "robot_defaults.odom_delay"),
            log=("heading",),
        ),
    )
}

#: (column or function, axis label, panel) drawn; panels share an axis when they share a label
PANELS: tuple[tuple[str, tuple[tuple[str, Callable[[Row], float]], ...], str], ...] = (
    (
        "leader RMS error [m]",
        (("x", lambda r: number(r, "leader.rms_x")), ("y", lambda r: number(r, "leader.rms_y"))),
        "linear",
    ),
    (
        "worst final speed error [m/s]",
        (("followers", lambda r: max(number(r, "consensus.max_abs_final_speed_error"), 1e-16)),),
        "log",
    ),
    (
        "worst heading error [rad]",
        (
            ("steady lag", lambda r: number(r, "consensus.max_abs_heading_lag")),
            ("final", lambda r: number(r, "consensus.max_abs_final_heading_error")),
        ),
        "linear",
    ),
    (
        "worst settling time [s]",
        (
            ("speed", lambda r: number(r, "consensus.speed_settling_time")),
            ("heading", lambda r: number(r, "consensus.heading_settling_time")),
        ),
        "linear",
    ),
    ("steps stood still (all followers)", (("unhealthy", unhealthy),), "linear"),
)

#: the table's columns: (header, value, the team offline's stated spread for it)
TABLE = (
    ("leader RMS x [m]", lambda r: number(r, "leader.rms_x"), 0.0),
    ("final speed err [m/s]", lambda r: number(r, "consensus.max_abs_final_speed_error"), 3e-16),
    ("heading lag [rad]", lambda r: number(r, "consensus.max_abs_heading_lag"), 0.0013),
    ("final heading err [rad]", lambda r: number(r, "consensus.max_abs_final_heading_error"), 0.0016),
    ("speed settling [s]", lambda r: number(r, "consensus.speed_settling_time"), 0.12),
    ("heading settling [s]", lambda r: number(r, "consensus.heading_settling_time"), 0.08),
    ("stood still [steps]", unhealthy, 5.0),
)


def read_rows(path: Path) -> list[Row]:
    with path.open(newline="") as stream:
        return list(csv.DictReader(stream))


# -- theory -------------------------------------------------------------------------------------
def base_setup(spec: SweepSpec):
    """The sweep's graph, control period (s) and leader turn rate omega_r (rad/s), from point 0."""
    scenario = spec.scenario(spec.points[0])
    reference = scenario.raw["reference"]
    return scenario.graph(), 1.0 / scenario.control_rate, float(reference["speed"]) / float(reference["radius"])


def message_delay_lag(spec: SweepSpec, delays: np.ndarray) -> np.ndarray:
    """The worst follower's steady heading lag (rad) under a fixed delay of every edge: ramp_lag
    with the received values max(1, ceil(d / h)) steps old (the one-step nominal delay included)."""
    graph, h, omega_r = base_setup(spec)
    steps = np.maximum(1, np.ceil(delays / h - 1e-9))
    return np.array([omega_r * float(np.max(ramp_lag(graph, received_delay=s * h))) for s in steps])


def mean_age_steps(row: Row) -> float:
    """The mean age, in control steps, of the state a follower holds under the row's loss (no
    delay): 1 (the nominal step) + the expected run of lost messages just before a decision,
    sum over n >= 1 of P(the last n all lost) = pi D (I - T D)^-1 1 for a Gilbert–Elliott chain
    (transition T, loss probabilities D = diag(loss_in_good, loss_in_bad), stationary pi; a
    message's state moves, then it is lost), 1 / (1 - p) for Bernoulli loss p."""
    model = row.get("network.default.loss.model")
    if model == "bernoulli":
        return 1.0 / (1.0 - number(row, "network.default.loss.p"))
    gb, bg, lg, lb = (
        number(row, f"network.default.loss.{k}")
        for k in ("p_good_to_bad", "p_bad_to_good", "loss_in_good", "loss_in_bad")
    )
    if gb + bg == 0.0:
        return 1.0 / (1.0 - lg)
    T = np.array([[1.0 - gb, gb], [bg, 1.0 - bg]])
    D = np.diag([lg, lb])
    pi = np.array([bg, gb]) / (gb + bg)
    return 1.0 + float(pi @ D @ np.linalg.solve(np.eye(2) - T @ D, np.ones(2)))


def loss_lag(spec: SweepSpec, rows: Sequence[Row], x: Callable[[Row], float]) -> tuple[np.ndarray, np.ndarray]:
    """The worst follower's steady heading lag (rad) if a lossy edge acted as a delay of the held
    state's mean age (ramp_lag is affine in the delay): (x, lag) at each swept loss."""
    graph, h, omega_r = base_setup(spec)
    by_x = {round(x(r), 9): r for r in rows}
    xs = np.array(sorted(by_x))
    ages = [mean_age_steps(by_x[v]) for v in xs]
    return xs, np.array([omega_r * float(np.max(ramp_lag(graph, received_delay=a * h))) for a in ages])


def odom_delay_margin(spec: SweepSpec) -> float:
    """The last odometry delay (s) with a stable sampled heading consensus: own value d steps old,
    received values d + 1 (the neighbour publishes its own delayed heading, heard a step later)."""
    graph, h, _ = base_setup(spec)
    d = 0
    while d < 10_000 and sampled_spectral_radius(graph, h, received_steps=d + 1, own_steps=d) < 1.0:
        d += 1
    return (d - 1) * h


# -- figures and tables -------------------------------------------------------------------------
def grouped(rows: Sequence[Row], x: Callable[[Row], float], y: Callable[[Row], float]) -> dict[float, list[float]]:
    by_x: dict[float, list[float]] = {}
    for row in rows:
        xv = round(x(row), 9)
        by_x.setdefault(xv, []).append(y(row))
    return dict(sorted(by_x.items()))


def draw(curve: Curve, spec: SweepSpec, rows: Sequence[Row], out: Path) -> Path:
    offline = [r for r in rows if r["path"] == "offline" and not r.get("error")]
    ros = [r for r in rows if r["path"] == "ros" and not r.get("error")]
    fig, axes = figure(2, 3, size=(13.0, 7.5))
    flat = [ax for line in axes for ax in line]
    colors = ("tab:blue", "tab:orange")
    for ax, (label, series, scale) in zip(flat, PANELS):
        for (name, y), color in zip(series, colors):
            groups = grouped(offline, curve.x, y)
            xs = np.array(list(groups))
            finite = [[v for v in vs if math.isfinite(v)] for vs in groups.values()]
            med = np.array([statistics.median(v) if v else math.nan for v in finite])
            lo = np.array([min(v) if v else math.nan for v in finite])
            hi = np.array([max(v) if v else math.nan for v in finite])
            ax.fill_between(xs, lo, hi, color=color, alpha=0.2, linewidth=0)
            ax.plot(xs, med, "-", color=color, label=f"{name} (offline median, min-max)")
            pts = [(curve.x(r), y(r)) for r in offline]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], ".", color=color, markersize=3)
            unsettled = sum(len(vs) - len(f) for vs, f in zip(groups.values(), finite))
            if unsettled:
                ax.plot([], [], " ", label=f"{name}: {unsettled} runs never settled")
            rx = [(curve.x(r), y(r)) for r in ros]
            ax.plot([p[0] for p in rx], [p[1] for p in rx], "x", color="black", markersize=8, mew=1.5)
        ax.plot([], [], "x", color="black", label="ROS path (cmas run --speed 0)")
        if curve.name == "message-delay" and label.startswith("worst heading"):
            grid = np.linspace(0.0, max(curve.x(r) for r in offline), 401)
            ax.plot(grid, message_delay_lag(spec, grid), ":", color="black", label="theory: omega_r ramp_lag")
        if curve.name.startswith("loss-") and label.startswith("worst heading"):
            xs, lag = loss_lag(spec, offline, curve.x)
            ax.plot(xs, lag, ":", color="black", label="mean-age estimate: omega_r ramp_lag(h E[age])")
        if curve.name == "odom-delay":
            margin = odom_delay_margin(spec)
            ax.axvline(margin, color="tab:red", linestyle="--", label=f"sampled margin {margin:.2f} s")
        if label.split()[1] in curve.log:
            scale = "log"
        ax.set_yscale(scale)
        if scale == "log":
            if label.split()[1] == "final":
                ax.set_ylim(bottom=1e-16, top=max(1.0, ax.get_ylim()[1]))
        ax.set_xlabel(curve.xlabel)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    flat[-1].set_axis_off()
    flat[-1].text(
        0.0,
        0.9,
        f"{curve.title}\n{spec.scenario(spec.points[0]).name} scenario, {duration_of(spec):g} s per run\n"
        f"{len(offline)} offline runs, {len(ros)} ROS-path runs\n"
        "swept:\n  " + "\n  ".join(spec.parameters),
        va="top",
        fontsize=9,
        wrap=True,
    )
    fig.suptitle(f"Robustness: {curve.title}")
    return save_figure(fig, out / f"robustness_{curve.name}.png")


def duration_of(spec: SweepSpec) -> float:
    return spec.duration or spec.scenario(spec.points[0]).duration


def fmt(value: float) -> str:
    if not math.isfinite(value):
        return "never"
    if value == 0.0:
        return "0"
    return f"{value:.3g}" if abs(value) >= 1e-3 else f"{value:.1e}"


def summary_table(curve: Curve, rows: Sequence[Row]) -> list[str]:
    offline = [r for r in rows if r["path"] == "offline" and not r.get("error")]
    lines = [f"{curve.xlabel} | " + " | ".join(h for h, _, _ in TABLE), "|".join(["---"] * (len(TABLE) + 1))]
    columns = [grouped(offline, curve.x, v) for _, v, _ in TABLE]
    for xv in columns[0]:
        cells = []
        for col in columns:
            vs = col[xv]
            finite = [v for v in vs if math.isfinite(v)]
            med = statistics.median(finite) if finite else math.nan
            never = len(vs) - len(finite)
            cell = (
                fmt(med)
                if len(vs) == 1
                else f"{fmt(med)} [{fmt(min(finite, default=math.nan))}, {fmt(max(finite, default=math.nan))}]"
            )
            cells.append(cell + (f" ({never} never)" if never else ""))
        lines.append(f"{xv:g} | " + " | ".join(cells))
    return ["| " + line + " |" for line in lines]


def ros_table(curve: Curve, rows: Sequence[Row]) -> list[str]:
    offline = {r["point"]: r for r in rows if r["path"] == "offline"}
    lines = ["| point | " + curve.xlabel + " | " + " | ".join(f"{h}: offline / ROS" for h, _, _ in TABLE) + " |"]
    lines.append("|" + "---|" * (len(TABLE) + 2))
    for r in rows:
        if r["path"] != "ros":
            continue
        o = offline.get(r["point"])
        if o is None or r.get("error"):
            lines.append(f"| {r['point']} | {curve.x(r):g} | ROS run failed: {r.get('error', 'no offline row')} |")
            continue
        cells = []
        for _, value, spread in TABLE:
            a, b = value(o), value(r)
            both_never = not math.isfinite(a) and not math.isfinite(b)
            diff = abs(a - b) if math.isfinite(a) and math.isfinite(b) else (0.0 if both_never else math.inf)
            mark = "" if diff <= spread else f" (diff {fmt(diff)})"
            cells.append(f"{fmt(a)} / {fmt(b)}{mark}")
        lines.append(f"| {r['point']} | {curve.x(r):g} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help=f"curves (default: all of {', '.join(CURVES)})")
    parser.add_argument("--runs", default=str(REPO / "runs" / "sweeps"), help="folder of the sweep folders")
    parser.add_argument("--out", default=str(REPO / "docs" / "figures"), help="folder of the PNGs")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in CURVES]
    if unknown:
        parser.error(f"unknown curve(s) {', '.join(unknown)} (curves: {', '.join(CURVES)})")
    for name in args.names or list(CURVES):
        curve, folder = CURVES[name], Path(args.runs) / name
        table = folder / "results.csv"
        if not table.is_file():
            print(f"robustness_figures: {name}: no {table}, skipped", file=sys.stderr)
            continue
        spec = load_sweep(folder / "sweep.yaml")
        rows = read_rows(table)
        path = draw(curve, spec, rows, Path(args.out))
        print(f"\n### {name}: {path.relative_to(REPO) if path.is_relative_to(REPO) else path}\n")
        if name == "message-delay":
            delays = sorted({curve.x(r) for r in rows})
            lags = message_delay_lag(spec, np.array(delays))
            print("theory (ramp_lag) heading lag [rad]: " + ", ".join(f"{x:g}: {v:.4f}" for x, v in zip(delays, lags)))
        if name.startswith("loss-"):
            xs, lag = loss_lag(spec, [r for r in rows if r["path"] == "offline"], curve.x)
            print(
                "mean-age estimate of the heading lag [rad]: " + ", ".join(f"{x:g}: {v:.4f}" for x, v in zip(xs, lag))
            )
        if name == "odom-delay":
            print(f"sampled margin of the odometry delay: {odom_delay_margin(spec):.3f} s")
        print("\n".join(summary_table(curve, rows)))
        print()
        print("\n".join(ros_table(curve, rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
