"""Benchmark (not a test): wall time of a 1000-point ``cmas sweep`` on 1 and on 2 Dask workers.

The spec is ``benchmarks/sweeps/bench-delay-loss.yaml`` (a random design of 1000 points over a
fixed message delay, Bernoulli loss and the network seed, 10 s of the paper mission each, on the
team offline only). Each round runs ``scripts/cmas sweep SPEC --out <fresh folder> --workers N``
for N = 1 and 2 (the order alternating from round to round), as a user would: the wall time is the
whole command's (interpreter start, local cluster start, every point, results.csv and figures),
beside the command's own figure (its final "(X s)": the points, the table and the figures). Each
worker is one process of one thread (BLAS held to one thread). The ratio is 1 worker's median
wall over 2 workers'.

    .venv/bin/python benchmarks/bench_sweep.py [--rounds 1] [--spec benchmarks/sweeps/bench-delay-loss.yaml] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import dask

from benchdoc import REPO, measured_on, write_section
from cmas_tools.commands.sweep import CHUNK, evaluate_chunk
from cmas_tools.sweep import load_sweep

SECTION = "## Sweep on Dask"
SPEC = REPO / "benchmarks" / "sweeps" / "bench-delay-loss.yaml"
WORKERS = (1, 2)


def debian() -> str:
    try:
        return Path("/etc/debian_version").read_text().strip()
    except OSError:
        return "unknown"


def timed(call) -> float:
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


def sweep_once(spec: Path, workers: int, out: Path) -> tuple[float, float, int]:
    """(wall s of the command, the command's own seconds, points) of one fresh sweep."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    command = [str(REPO / "scripts" / "cmas"), "sweep", str(spec), "--out", str(out)]
    command += ["--workers", str(workers), "--progress", "off"]
    start = time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"bench: {' '.join(command)} exited with {done.returncode}:\n{done.stdout}{done.stderr}")
    own = re.search(r"sweep: (\d+) rows in .*\(([0-9.]+) s\)", done.stdout)
    if own is None:
        sys.exit(f"bench: no summary line in the output of {' '.join(command)}:\n{done.stdout}")
    return wall, float(own.group(2)), int(own.group(1))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--spec", default=str(SPEC), help="sweep spec (default: the 1000-point benchmark)")
    parser.add_argument("--rounds", type=int, default=1, help="repetitions of each worker count (median shown)")
    parser.add_argument("--write", help="Markdown file whose section to replace or append (docs/benchmarks.md)")
    args = parser.parse_args()
    spec = Path(args.spec).resolve()
    # one task's work, in this process: what a worker does per CHUNK points (the spec is loaded once
    # by the command and sent to each worker once)
    load = statistics.median(timed(lambda: load_sweep(spec)) for _ in range(3))
    loaded = load_sweep(spec)
    chunk = list(loaded.points[: min(CHUNK, len(loaded.points))])
    task = statistics.median(timed(lambda: evaluate_chunk(loaded, chunk)) for _ in range(3))
    print(f"bench: one task of {len(chunk)} points: {task:.2f} s; loading the spec once: {load:.2f} s", file=sys.stderr)
    times: dict[int, list[tuple[float, float]]] = {n: [] for n in WORKERS}
    points = 0
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        for r in range(args.rounds):
            for n in WORKERS if r % 2 == 0 else WORKERS[::-1]:
                one_wall, one_own, points = sweep_once(spec, n, Path(tmp) / f"round{r}-workers{n}")
                times[n].append((one_wall, one_own))
                print(
                    f"bench: {points} points, {n} worker(s): {one_wall:.1f} s wall ({one_own:.1f} s in the sweep)",
                    file=sys.stderr,
                )
    med = statistics.median
    wall = {n: med(w for w, _ in times[n]) for n in WORKERS}
    own = {n: med(o for _, o in times[n]) for n in WORKERS}
    ratio, ratio_own = wall[1] / wall[2], own[1] / own[2]
    lines = [
        "| local Dask cluster | wall, each round [s] | wall, median [s] | points per second | the sweep's own time, median [s] |",
        "|---|---|---|---|---|",
    ]
    for n in WORKERS:
        each = ", ".join(f"{w:.1f}" for w, _ in times[n])
        lines.append(
            f"| {n} worker{'s' if n > 1 else ''} | {each} | {wall[n]:.1f} | {points / wall[n]:.1f} | {own[n]:.1f} |"
        )
    relative = spec.relative_to(REPO) if spec.is_relative_to(REPO) else spec
    section = (
        f"{SECTION}\n\n{measured_on()}; Debian {debian()}, Python {platform.python_version()}, Dask "
        f"{dask.__version__}. {args.rounds} round(s), the order of the worker counts alternating. Command:\n\n"
        f"```\n.venv/bin/python benchmarks/bench_sweep.py --rounds {args.rounds}\n```\n\n"
        f"Each round runs `scripts/cmas sweep {relative} --out <fresh folder> --workers N --progress off` "
        f"for N = 1 and 2: {points} points of a random design over a fixed delay of every state message "
        "(0-0.3 s), Bernoulli loss (0-50 %) and the network seed, 10 s of the paper mission each, on the team "
        "offline (batches of 16 points per Dask task; no ROS). Wall: the whole command (interpreter, local "
        "cluster, points, results.csv, figures); the sweep's own time is the one it prints (points, table, "
        "figures). Workers: one process of one thread each.\n\n"
        + "\n".join(lines)
        + f"\n\n1 worker / 2 workers, same command: **{ratio:.2f}x** wall ({ratio_own:.2f}x the sweep's own time).\n"
        + f"\nOne Dask task of {len(chunk)} points, timed in the benchmark's own process (median of 3): "
        f"{task:.2f} s (`cmas_tools.commands.sweep.evaluate_chunk`: the simulations and their figures). Loading "
        f"and validating the whole spec ({points} points) takes {load:.2f} s; the command does it once and sends "
        "the spec to each worker once (`client.scatter`).\n"
    )
    print(section)
    if args.write:
        write_section(SECTION, section, REPO / args.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
