"""Benchmark (not a test): how long a run's first control steps took, from its bag.

Each step's wall time is the gap between two consecutive leader odometries' receive times (the
recorder's log time): in a lockstep run (``--speed 0``) a step lasts as long as the team takes to
answer it, so the first steps against the median show the start transient without the pacing's
noise.

    .venv/bin/python benchmarks/first_steps.py runs/<run>/bag [--steps 8]
"""

from __future__ import annotations

import argparse

import numpy as np

from cmas_tools.bag.reader import open_bag, read_messages


def step_walls(bag: str, topic: str = "/leader/odom") -> np.ndarray:
    """The wall seconds between consecutive messages of ``topic`` (log times)."""
    times = np.array([1e-9 * m.log_time_ns for m in read_messages(open_bag(bag), [topic], decode=False)])
    return np.diff(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bag")
    parser.add_argument("--steps", type=int, default=8)
    args = parser.parse_args()
    walls = 1e3 * step_walls(args.bag)
    first = ", ".join(f"{w:.1f}" for w in walls[: args.steps])
    print(f"first {args.steps} steps [ms]: {first}; median of {len(walls)}: {np.median(walls):.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
