#!/usr/bin/env python3
"""Tune Kanayama's (kx, ky, ktheta) on the shipped scenarios by the procedure of
cmas_tools.analysis.tuning (grid, then compass search; leader alone, offline simulator), each at
the peak-input budget of the design it is compared with, and print the result beside the
default (1, 25, 10) and the compared design.

    .venv/bin/python benchmarks/tune_kanayama.py [--json FILE]

Cases:
- paper, at the default's own peaks (1.80 m/s, 3.34 rad/s): the tuned law against the default at
  the same peak input;
- paper, at the peaks of the scenario's convex design (gains/repaired.json): the gains shipped in
  paper.yaml (and paper-faults, paper-lossy, paper-switching, which share its leader);
- paper-limited, with a TurtleBot3 Burger's limits in the loop (every design sends at most
  0.22 m/s, 2.84 rad/s): the gains shipped in paper-limited.yaml.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

from cmas_common.atomic import write_json_atomic
from cmas_leader.kanayama import KanayamaController
from cmas_tools.analysis.tuning import Budget, Mission, evaluate, tune_kanayama
from cmas_tools.scenario import load_scenario


def row(label, gains, e):
    g = f"({gains['kx']:.3g}, {gains['ky']:.3g}, {gains['ktheta']:.3g})" if gains else "–"
    settle = "never" if e.settling_time is None else f"{e.settling_time:.1f}"
    return (
        f"| {label} | {g} | {e.rms:.4f} | {e.rms_x:.4f} | {e.rms_y:.4f} | {e.rms_second_half:.1e} | "
        f"{e.peak_v:.3f} | {e.peak_omega:.3f} | {e.energy:.2f} | {settle} |"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args(argv)
    print(
        f"# Kanayama tuning, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.node()}, "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print()
    print(
        "| case | (kx, ky, ktheta) | RMS norm (m) | RMS x | RMS y | RMS 2nd half | peak v | peak omega | energy | settles < 5 cm (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    out = {}
    paper = load_scenario("paper")
    limited = load_scenario("paper-limited")
    default = KanayamaController(1.0, 25.0, 10.0)
    cases = []
    m = Mission.from_scenario(paper)
    d = evaluate(default, m)
    cases.append(("paper, at the default's peaks", m, Budget.of(d), d, None))
    convex, _ = paper.leader_law(paper.duration, controller="convex")
    c = evaluate(convex, m)
    cases.append(("paper, at the repaired convex design's peaks", m, Budget.of(c), d, ("convex repaired", c)))
    ml = Mission.from_scenario(limited)
    dl = evaluate(default, ml)
    convex_l, _ = limited.leader_law(limited.duration, controller="convex")
    cl = evaluate(convex_l, ml)
    cases.append(
        (
            "paper-limited (Burger limits in the loop)",
            ml,
            Budget(limited.v_max, limited.omega_max),
            dl,
            ("convex bounded", cl),
        )
    )
    for label, mission, budget, base, compared in cases:
        started = time.perf_counter()
        result = tune_kanayama(mission, budget, progress=lambda s: print(s, file=sys.stderr))
        wall = time.perf_counter() - started
        print(row(f"{label}: default", {"kx": 1.0, "ky": 25.0, "ktheta": 10.0}, base))
        if compared:
            print(row(f"{label}: {compared[0]}", None, compared[1]))
        print(
            row(
                f"{label}: **tuned** ({result.n_evaluations} evaluations, {wall:.0f} s)",
                result.gains,
                result.evaluation,
            )
        )
        out[label] = {
            "budget": {"v": budget.v, "omega": budget.omega},
            "gains": result.gains,
            "tuned": result.evaluation.to_dict(),
            "default": base.to_dict(),
            "compared": None if compared is None else {"name": compared[0], **compared[1].to_dict()},
            "evaluations": result.n_evaluations,
            "wall_s": wall,
        }
    if args.json:
        write_json_atomic(args.json, out)  # whole or not at all
    return 0


if __name__ == "__main__":
    sys.exit(main())
