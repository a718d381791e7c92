"""Benchmark (not a test): a team too large to keep up in real time, asked to hold the pace.

The paper scenario with 60 followers in a chain (follower_1 hears the leader, each next one the
previous; poses 1 m apart), one process, ``cmas run --speed 1 --require-pace`` for 5 s: the team
falls behind real time, the summary and metrics.json say so, and the run, asked to hold the pace,
is degraded (exit 2). 30 followers nearly kept up on a 2-core machine (7 late steps of 251,
real-time factor 0.998); 60 reached x0.457 (2026, 2 cores). It was a test (about 60 s of wall
time); tests/tools/test_lockstep.py keeps the claim on a short run that cannot hold x200
(``test_a_run_behind_its_pace_is_right_and_fails_only_a_required_pace``), and
benchmarks/bench_scale.py measures where real time ends against the team's size.

    .venv/bin/python benchmarks/bench_required_pace.py [--followers 60] [--domain-id N]
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
CMAS = REPO / "scripts" / "cmas"
PAPER = REPO / "ros2_ws" / "src" / "cmas_tools" / "scenarios" / "paper.yaml"


def chain_scenario(folder: Path, followers: int) -> Path:
    """The paper scenario with ``followers`` in a chain; its package:// gain paths are valid anywhere."""
    data = copy.deepcopy(yaml.safe_load(PAPER.read_text()))
    data["name"] = f"chain-{followers}"
    data["followers"] = [
        {
            "id": f"follower_{i}",
            "pose": [2.0, 2.0 - i, math.pi / 2],
            "speed": 0.0,
            **({"leader_weight": 1.0} if i == 1 else {"neighbours": {f"follower_{i - 1}": 1.0}}),
        }
        for i in range(1, followers + 1)
    ]
    path = folder / "chain.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def summary_of(stdout: str) -> list[str]:
    """The summary lines after ``run: started``, without their ``run:`` prefix."""
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("run: started")) + 1
    return [line.removeprefix("run:").strip() for line in lines[start:]]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--followers", type=int, default=60)
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--domain-id", type=int, default=90)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "run"
        command = [str(CMAS), "run", "--out", str(out), "--progress", "off", "--no-viz", "--one-process"]
        command += ["--scenario", str(chain_scenario(Path(folder), args.followers)), "--duration", str(args.duration)]
        command += ["--speed", "1", "--require-pace", "--domain-id", str(args.domain_id)]
        env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        result = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env)
        metrics = json.loads((out / "bag" / "metrics.json").read_text())
    health = metrics["health"]
    summary = summary_of(result.stdout)
    print(f"{args.followers} followers: exit {result.returncode}, status {metrics['status']}")
    print(f"real_time_factor {health['real_time_factor']}, late_steps {health['late_steps']}")
    print("\n".join(summary[:3]))
    held = not (
        result.returncode == 2
        and metrics["status"] == "degraded"
        and health["pace_required"] is True
        and health["real_time_factor"] < 1.0
        and health["late_steps"] > 0
        and summary[0] == "status: degraded"
        and summary[1].startswith("pace: x1 asked, ")
        and summary[1].endswith("(not held, required)")
        and any(line.startswith("- pace: ") for line in summary)
    )
    print("the team kept up (or the run did not say it fell behind)" if held else "fell behind, and said so")
    return 1 if held else 0


if __name__ == "__main__":
    sys.exit(main())
