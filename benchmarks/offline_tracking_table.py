#!/usr/bin/env python3
"""Offline leader tracking on the paper scenario: RMS x/y of every controller, with and without
a TurtleBot3 Burger's actuator limits, beside the paper's figures.

Scenario (scenarios/paper.yaml as we read the paper): reference circle centred (0, 0), radius
2 m, counter-clockwise at v_r = 0.2 m/s, at (2, 0) heading pi/2 at t = 0; leader starts at
(2, 2, pi/2); one lap (62.83 s); control at 50 Hz, RK4 at 200 Hz. RMS is over the control
instants, over time (trapezoid), world frame: over the whole lap and over its second half.

    .venv/bin/python benchmarks/offline_tracking_table.py [--gains-dir gains] [--duration S]

A benchmark, not a test: it prints a Markdown table. "peak asked" is the largest command the
law computed (before saturation); "zeta clipped" the share of control steps whose scheduling
vector left the synthesis box. A gain file that is missing or damaged is reported in its row.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from cmas_common.actuators import ActuatorLimits
from cmas_common.resources import share_path
from cmas_leader.convex_law import ConvexController
from cmas_leader.gainfile import load_gains, verify
from cmas_leader.kanayama import KanayamaController
from cmas_leader.trajectories import Circle
from cmas_tools.analysis.metrics import tracking_summary
from cmas_tools.analysis.offline import simulate_tracking

REPO = Path(__file__).resolve().parents[1]
PAPER_RMS = (0.0145, 0.0261)  # m, Section 6.1
PAPER_CIRCLE = Circle(center=(0.0, 0.0), radius=2.0, speed=0.2, direction=1, start_phase=0.0)
PAPER_START = (2.0, 2.0, math.pi / 2)
BURGER = ActuatorLimits(0.22, 2.84)

#: (row label, gain file name, or Kanayama gains)
CONTROLLERS = [
    ("convex, repaired gains", "repaired.json"),
    ("convex, bounded gains", "bounded.json"),
    ("convex, Appendix gains (uncertified)", "paper-appendix.json"),
    ("Kanayama, default (1, 25, 10)", {}),
    ("Kanayama, 1990 paper (10, 64, 16)", {"kx": 10.0, "ky": 64.0, "ktheta": 16.0}),
]


def make(spec, gains_dir):
    """The controller of a table row, and a note on its certificate."""
    if isinstance(spec, dict):
        return KanayamaController(**spec), ""
    path = gains_dir / spec
    gains = load_gains(path)
    failed = gains.certified and not verify(path).passed
    return ConvexController(gains), " (CERTIFICATE DOES NOT VERIFY)" if failed else ""


def run_row(controller, limits, duration, control_rate, physics_rate):
    run = simulate_tracking(
        controller,
        PAPER_CIRCLE,
        PAPER_START,
        duration,
        control_rate=control_rate,
        physics_rate=physics_rate,
        limits=limits,
    )
    summary = tracking_summary(run.t, run.pose, run.reference, run.command)
    summary["peak_v_raw"] = float(abs(run.command_raw[:, 0]).max())
    summary["peak_omega_raw"] = float(abs(run.command_raw[:, 1]).max())
    scheduled = hasattr(controller, "space")
    summary["clipped"] = f"{100 * run.zeta_clipped.mean():.0f} %" if scheduled else "–"
    summary["final_error"] = float(abs(run.world_error[-1]).max())
    return summary


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gains-dir", type=Path, default=share_path("cmas_leader", "gains"))
    parser.add_argument("--duration", type=float, default=PAPER_CIRCLE.period)
    parser.add_argument("--control-rate", type=float, default=50.0)
    parser.add_argument("--physics-rate", type=float, default=200.0)
    args = parser.parse_args(argv)

    print(
        f"Paper scenario, {args.duration:.2f} s, control {args.control_rate:g} Hz, "
        f"physics {args.physics_rate:g} Hz; RMS over time (trapezoid) in m (world frame), second half from "
        f"{args.duration / 2:.2f} s; limits: |v| <= {BURGER.v_max} m/s, "
        f"|omega| <= {BURGER.omega_max} rad/s (TurtleBot3 Burger)\n"
    )
    print(
        "| controller | limits | RMS x | RMS y | RMS x, 2nd half | RMS y, 2nd half | "
        "final error | settle (5 cm) | peak asked v, omega | zeta clipped |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    print(
        f"| paper, Section 6.1 (as reported) | none | {PAPER_RMS[0]:.4f} | {PAPER_RMS[1]:.4f} | – | – | – | – | – | – |"
    )
    started = time.perf_counter()
    for label, spec in CONTROLLERS:
        try:
            controller, note = make(spec, args.gains_dir)
        except ValueError as error:  # missing or damaged gain file
            print(f"| {label} | – | {error} | | | | | | | |")
            continue
        for limits_label, limits in (("none", None), ("Burger", BURGER)):
            if hasattr(controller, "reset_counters"):
                controller.reset_counters()
            s = run_row(controller, limits, args.duration, args.control_rate, args.physics_rate)
            settle = "–" if s["settling_time"] is None else f"{s['settling_time']:.1f} s"
            print(
                f"| {label}{note} | {limits_label} | {s['rms_x']:.4f} | {s['rms_y']:.4f} | "
                f"{s['rms_x_after_transient']:.1e} | {s['rms_y_after_transient']:.1e} | "
                f"{s['final_error']:.1e} | {settle} | "
                f"{s['peak_v_raw']:.2f}, {s['peak_omega_raw']:.2f} | "
                f"{s['clipped']} |"
            )
    print(f"\n({time.perf_counter() - started:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
