#!/usr/bin/env python3
"""Synthesis and control-law timing: the 32-vertex repaired Theorem 1 with Clarabel and SCS, the
bounded design, and one evaluation of the convex law.

    .venv/bin/python benchmarks/bench_synthesis.py [--repeats N] [--no-scs] [--no-write]

A benchmark, not a test. Prints a Markdown table and, unless --no-write, replaces the section
"## Synthesis and control law" of docs/benchmarks.md (other sections are left alone).
Wall time = building the affine maps + CVXPY compile + solve (what `cmas synth` waits for,
without the Python and CVXPY import); solver time is the solver's own report.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
import timeit
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchdoc import DOC, REPO, measured_on, write_section  # noqa: E402
from cmas_common.resources import share_path  # noqa: E402

SECTION = "## Synthesis and control law"


def time_synthesis(config, repeats: int):
    from cmas_leader.synthesis import Certified, synthesize

    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        outcome = synthesize(config)
        total = time.perf_counter() - start
        if not isinstance(outcome, Certified):
            raise SystemExit(f"{config.formulation} with {config.solver}: no certificate ({outcome.reason})")
        runs.append((outcome.solver.wall_time, outcome.solver.solve_time, total, outcome))
    return runs


def law_times(gains_path: Path, number: int = 20000):
    from cmas_leader.convex_law import ConvexController
    from cmas_leader.tracking import ReferenceSample

    ctrl = ConvexController.from_file(gains_path)
    ref = ReferenceSample(2.0, 0.0, np.pi / 2, 0.2, 0.1)
    pose = np.array([2.05, 0.1, np.pi / 2 + 0.05])
    zeta = np.array([0.1, 0.2, 0.1, -0.05, 0.99])
    state = np.array([-0.05, 0.1, 0.05])
    best = lambda f: min(timeit.repeat(f, number=number, repeat=7)) / number * 1e6  # noqa: E731
    return best(lambda: ctrl.feedback(zeta, state)), best(lambda: ctrl.command(pose, ref))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="Clarabel runs per problem")
    parser.add_argument("--no-scs", action="store_true", help="skip SCS (tens of seconds)")
    parser.add_argument("--no-write", action="store_true", help="do not touch docs/benchmarks.md")
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    import cvxpy  # noqa: F401  (import time reported separately)

    import_time = time.perf_counter() - t0
    from cmas_leader.synthesis import load_config

    repaired = load_config(share_path("cmas_leader", "config", "synthesis", "repaired.yaml"))
    bounded = load_config(share_path("cmas_leader", "config", "synthesis", "bounded.yaml"))
    rows = []

    def row(label, runs):
        walls = [r[0] for r in runs]
        solves = [r[1] for r in runs]
        rep = runs[-1][3].verification
        psi = next((c for c in rep.checks if c.name.startswith(("Psi", "Theta"))), None)
        rows.append(
            (
                label,
                walls[0],
                statistics.median(walls),
                statistics.median(solves),
                runs[-1][3].solver.status,
                psi.worst if psi else float("nan"),
            )
        )
        return statistics.median(walls), statistics.median(solves)

    print(f"repaired, Clarabel x{args.repeats} ...", file=sys.stderr)
    cl_wall, cl_solve = row("repaired, 32 vertices, Clarabel", time_synthesis(repaired, args.repeats))
    print(f"bounded, Clarabel x{args.repeats} ...", file=sys.stderr)
    row("bounded PDC, 8 vertices, Clarabel", time_synthesis(bounded, args.repeats))
    ratio = None
    if not args.no_scs:
        print("repaired, SCS x1 (tens of seconds) ...", file=sys.stderr)
        scs_wall, scs_solve = row("repaired, 32 vertices, SCS", time_synthesis(replace(repaired, solver="scs"), 1))
        ratio = (scs_wall / cl_wall, scs_solve / cl_solve)
    feedback_us, command_us = law_times(share_path("cmas_leader", "gains", "repaired.json"))

    lines = [
        "| problem | first wall [s] | median wall [s] | median solver [s] | status | worst "
        "largest eig of Psi_i / Theta |",
        "|---|---|---|---|---|---|",
    ]
    lines += [f"| {r[0]} | {r[1]:.3f} | {r[2]:.3f} | {r[3]:.3f} | {r[4]} | {r[5]:.4g} |" for r in rows]
    table = "\n".join(lines)
    law = (
        f"| convex law, one evaluation | time [µs] |\n|---|---|\n"
        f"| `ConvexController.feedback(zeta, e)` (memberships + blend) | {feedback_us:.1f} |\n"
        f"| `ConvexController.command(pose, ref)` (error, zeta, law, output) | "
        f"{command_us:.1f} |"
    )
    print(table)
    print()
    print(law)
    if ratio:
        print(f"\nSCS / Clarabel: {ratio[0]:.0f}x wall, {ratio[1]:.0f}x solver time")

    if not args.no_write:
        cmd = "  ".join(["", ".venv/bin/python benchmarks/bench_synthesis.py"] + (argv or sys.argv[1:]))
        ratio_line = (
            f"SCS / Clarabel on the same repaired problem: **{ratio[0]:.0f}x** wall "
            f"time, **{ratio[1]:.0f}x** solver time (target: at least 20x).\n"
            if ratio
            else "SCS not run (--no-scs).\n"
        )
        text = (
            f"{SECTION}\n\n"
            f"{measured_on()}; Python {platform.python_version()}, CVXPY import {import_time:.2f} s "
            f"(not included below). Command:\n\n```\n{cmd.strip()}\n```\n\n"
            f"Wall = affine maps of the LMIs + CVXPY compile + solve, i.e. all of "
            f"`cmas synth` but the imports and the file write; first run, then the median of "
            f"{args.repeats} (SCS: one run). Target: Clarabel under 1 s.\n\n"
            f"{table}\n\n{ratio_line}\n"
            f"{law}\n\nTarget: one control-law evaluation under 20 µs (best of 7 x 20000 "
            f"calls; `command` includes `tracking_error` and building the `ControlOutput`).\n"
        )
        write_section(SECTION, text)
        print(f"\nwrote the section to {DOC.relative_to(REPO)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
