"""Benchmark (not a test): how fast the team offline simulates the paper team, one run and batches.

The paper scenario's team (leader + 5 followers, 50 Hz control, 200 Hz physics, one lap of
62.83 s) simulated by :mod:`cmas_tools.analysis.team_offline`: the scalar per-run loop
(``simulate_team_reference`` of tests/tools/team_reference.py, the nodes' arithmetic robot by
robot: the baseline), one run of the vectorised simulator, and batches of runs that differ in
their odometry noise seed (noise
0.001 m / 0.001 rad, so that every run, the leader's too, is its own) and in a fixed delay of
every state message (run r of R: 0.2 r / R s, through cmas_common.impairments). Real-time factor =
simulated seconds of all runs / wall seconds; the ratio is against the baseline's factor,
measured in the same command. One core: BLAS is held to one thread, and the process's CPU time
is shown beside the wall time.

    .venv/bin/python benchmarks/bench_team_offline.py [--batches 1 16 64 256] [--rounds 3] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"  # one core, before numpy loads

import argparse
import platform
import statistics
import sys
import time

from benchdoc import REPO, measured_on, write_section
from cmas_common.impairments import ChannelSpec, Delay, NetworkSpec
from cmas_common.resources import share_path
from cmas_tools.analysis.team_offline import RunSpec, simulate_team, team_model
from cmas_tools.scenario import load_scenario

sys.path.insert(0, str(REPO / "tests" / "tools"))  # the scalar reference, the tests' oracle
from team_reference import simulate_team_reference

SECTION = "## Team offline"


def runs_of(count: int) -> list[RunSpec]:
    return [
        RunSpec(
            noise_seed=r,
            position_std=0.001,
            heading_std=0.001,
            network=NetworkSpec(seed=r, default=ChannelSpec(Delay("fixed", value=0.2 * r / count))),
        )
        for r in range(count)
    ]


def timed(call) -> tuple[float, float]:
    """(wall s, CPU s of this process) of ``call()``."""
    cpu0, wall0 = time.process_time(), time.perf_counter()
    call()
    return time.perf_counter() - wall0, time.process_time() - cpu0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256], help="runs per batch")
    parser.add_argument("--rounds", type=int, default=3, help="repetitions of each (the median is shown)")
    parser.add_argument("--write", help="Markdown file whose section to replace (e.g. docs/benchmarks.md)")
    args = parser.parse_args()
    scenario = load_scenario(share_path("cmas_tools", "scenarios", "paper.yaml"))
    model = team_model(scenario)
    lap = model.duration
    med = statistics.median

    rows = []
    base = [timed(lambda: simulate_team_reference(model, runs_of(1)[0])) for _ in range(args.rounds)]
    base_wall, base_cpu = med(w for w, _ in base), med(c for _, c in base)
    base_rtf = lap / base_wall
    print(f"bench: scalar per-run loop: {base_wall:.2f} s per lap (x{base_rtf:.0f} real time)", file=sys.stderr)
    rows.append(("scalar per-run loop (baseline)", 1, base_wall, base_cpu, base_rtf))
    for count in args.batches:
        specs = runs_of(count)
        times = [timed(lambda specs=specs: simulate_team(model, specs)) for _ in range(args.rounds)]
        wall, cpu = med(w for w, _ in times), med(c for _, c in times)
        rtf = count * lap / wall
        print(f"bench: batch of {count}: {wall:.2f} s (x{rtf:.0f} real time in aggregate)", file=sys.stderr)
        rows.append((f"vectorised, batch of {count}", count, wall, cpu, rtf))

    lines = [
        "| simulator | runs | wall [s] | CPU [s] | runs per second | real-time factor (aggregate) | against the baseline |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, count, wall, cpu, rtf in rows:
        lines.append(
            f"| {name} | {count} | {wall:.2f} | {cpu:.2f} | {count / wall:.2f} | {rtf:.0f}x | {rtf / base_rtf:.1f}x |"
        )
    single = next(r for r in rows if r[1] == 1 and r[0].startswith("vectorised")) if 1 in args.batches else None
    best = max(rows[1:], key=lambda r: r[4])
    reading = (
        f"Reading: one run of the vectorised simulator is {single[4]:.0f}x real time "
        f"({single[4] / base_rtf:.1f}x the scalar loop's {base_rtf:.0f}x); "
        if single
        else ""
    ) + (
        f"in aggregate, a batch of {best[1]} runs reaches {best[4]:.0f}x real time ({best[1] / best[2]:.1f} laps per "
        f"second, {best[4] / base_rtf:.0f}x the baseline) on one core."
    )
    section = (
        f"{SECTION}\n\n{measured_on()}; Debian {_debian()}, Python {platform.python_version()}, numpy "
        f"{_numpy()}. Median of {args.rounds} rounds. Command:\n\n```\n"
        f".venv/bin/python benchmarks/bench_team_offline.py --batches {' '.join(map(str, args.batches))} "
        f"--rounds {args.rounds}\n```\n\n"
        f"The paper team (leader + 5 followers, 50 Hz control, 200 Hz physics), one lap ({lap:g} s simulated) per "
        f"run, in `cmas_tools.analysis.team_offline`: the baseline is `simulate_team_reference` "
        f"(tests/tools/team_reference.py), the scalar loop "
        f"that calls the nodes' functions robot by robot (each run of a batch equals it bit for bit); "
        f"`simulate_team` runs a batch as arrays (runs, robots, ...). The runs of a batch differ in their "
        f"odometry noise seed (0.001 m, 0.001 rad) and in a fixed delay of every state message (run r of R: "
        f"0.2 r / R s). One core: BLAS held to one thread (CPU time beside wall "
        f"time).\n\n" + "\n".join(lines) + "\n\n" + reading + "\n"
    )
    print(section)
    if args.write:
        write_section(SECTION, section, REPO / args.write)
    return 0


def _debian() -> str:
    try:
        return open("/etc/debian_version").read().strip()
    except OSError:
        return "unknown"


def _numpy() -> str:
    import numpy

    return numpy.__version__


if __name__ == "__main__":
    sys.exit(main())
