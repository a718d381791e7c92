"""Benchmark (not a test): the same mission run by two source trees, as an A/B in one command.

For a refactor that must change no result and cost nothing: **A** a baseline checkout (a git
worktree of an older commit, ``--baseline-tree``; its five Python packages put first on
``PYTHONPATH``, so its code runs on this venv), **B** this tree. Each round runs the scenario
lockstep (``cmas run --speed 0``) with both, the order alternating, and compares the CPU seconds
per simulated second of the nodes (``metrics.json`` runtime ``nodes_cpu_s``) and the leader's RMS
(which must be equal). The team is a generated binary tree of ``--robots`` robots on the paper
scenario, so both trees read the same file.

    git worktree add --detach /tmp/before <commit> && ln -s "$PWD/.venv" /tmp/before/.venv
    .venv/bin/python benchmarks/bench_trees.py --baseline-tree /tmp/before [--robots 25] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
from pathlib import Path

from benchdoc import REPO as ROOT
from benchdoc import measured_on

PACKAGES = ("cmas_common", "cmas_leader", "cmas_follower", "cmas_sim", "cmas_tools")


def tree_environment(tree: Path | None) -> dict[str, str]:
    """The environment that runs ``tree``'s code (None: this tree's, as installed)."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join(str(tree / "ros2_ws" / "src" / p) for p in PACKAGES)
    return env


def run(tree: Path | None, scenario: Path, out: Path, args) -> dict:
    cmas = str((tree or ROOT) / "scripts" / "cmas")
    result = subprocess.run(
        [cmas, "run", "--scenario", str(scenario), "--out", str(out), "--speed", "0", "--layout", args.layout,
         "--duration", str(args.duration), "--progress", "off", "--no-viz", "--domain-id", str(args.domain_id)],
        capture_output=True, text=True, timeout=1800, env=tree_environment(tree),
    )  # fmt: skip
    if result.returncode != 0:
        raise SystemExit(f"cmas run ({tree or 'this tree'}) failed ({result.returncode}):\n{result.stderr[-2000:]}")
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    return {
        "cpu_s_per_sim_s": metrics["runtime"]["nodes_cpu_s"] / metrics["duration"],
        "rms": (metrics["leader"]["rms_x"], metrics["leader"]["rms_y"]),
        "load": os.getloadavg()[0],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-tree", type=Path, required=True, help="a checkout of the baseline commit")
    parser.add_argument("--robots", type=int, default=25)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--layout", default="one-process")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "25")))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="cmas-trees-") as tmp:
        folder = Path(tmp)
        scenario = folder / "team.yaml"
        subprocess.run(
            [str(ROOT / "scripts" / "cmas"), "scenario", "generate", "--followers", str(args.robots - 1), "--graph",
             "tree", "--out", str(scenario)],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
        ratios = []
        for k in range(args.rounds):
            order = ("A", "B") if k % 2 == 0 else ("B", "A")
            trees = {"A": args.baseline_tree.resolve(), "B": None}
            row = {name: run(trees[name], scenario, folder / f"{name}{k}", args) for name in order}
            ratio = row["B"]["cpu_s_per_sim_s"] / row["A"]["cpu_s_per_sim_s"]
            ratios.append(ratio)
            same = "equal" if row["A"]["rms"] == row["B"]["rms"] else f"DIFFER {row['A']['rms']} {row['B']['rms']}"
            print(
                f"round {k + 1}: A {row['A']['cpu_s_per_sim_s']:.3f}, B {row['B']['cpu_s_per_sim_s']:.3f} CPU s per "
                f"sim s, B/A {ratio:.3f}; leader RMS {same}; load {row['A']['load']:.1f}/{row['B']['load']:.1f}",
                flush=True,
            )
    print(f"{measured_on()}: median B/A over {args.rounds} rounds {statistics.median(ratios):.3f} "
          f"(spread {min(ratios):.3f}-{max(ratios):.3f})")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
