"""Benchmark (not a test): the price of the team layer on the ROS path, as an A/B in one command.

A generated team of N robots (the leader and N - 1 followers in a ring 0.6 m apart, k-nearest
graph, TurtleBot3 Burger limits, the leader on a 4 m circle at 0.1 m/s so every place is within
0.9 v_max) runs lockstep (``cmas run --speed 0 --layout one-process``) twice per round, the order
alternating: **A** the paper protocol without the safety filter (the team as it was), **B** the
formation protocol with the observer, the safety filter in every agent and the simulator's range
sensor. Each run's CPU seconds per simulated second (``metrics.json`` runtime ``nodes_cpu_s`` over
the mission) are compared: the median of B / A over the rounds is the layer's price. B's
closest approach and collisions are printed too (the layer must also do its job).

    .venv/bin/python benchmarks/bench_team_layer.py [--robots 25] [--duration 20] [--rounds 3] [--radius 4]
        [--write docs/benchmarks.md] [--realtime]

``--realtime``: the runs at real time instead (``--speed 1``), each one's late control steps
printed beside its CPU: the real-time limit with the layer on and off (issue 23).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
from pathlib import Path

import yaml

from benchdoc import REPO as ROOT
from benchdoc import measured_on, write_section

CMAS = str(ROOT / "scripts" / "cmas")
SECTION = "## The team layer's price (formation, observer, safety filter)"


def base_scenario(folder: Path, radius: float = 4.0) -> Path:
    """The formation scenario on a circle of ``radius`` at 0.1 m/s (4 m: wide and slow enough for a
    24-robot ring; 10 m for 49)."""
    data = yaml.safe_load((ROOT / "ros2_ws/src/cmas_tools/scenarios/formation.yaml").read_text())
    data["reference"].update(radius=radius, speed=0.1)
    data["leader"]["pose"] = [0.0, -radius, 0.0]
    path = folder / "wide.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def variants(folder: Path, robots: int, radius: float = 4.0) -> dict[str, Path]:
    """A (paper, no filter) and B (formation, observer, filter, sensing) of one generated team."""
    layer = folder / "with-layer.yaml"
    subprocess.run(
        [CMAS, "scenario", "generate", "--followers", str(robots - 1), "--graph", "k-nearest", "--formation",
         "circle", "--spacing", "0.6", "--base", str(base_scenario(folder, radius)), "--out", str(layer), "--force"],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    data = yaml.safe_load(layer.read_text())
    data.pop("protocol")
    for follower in data["followers"]:
        follower.pop("place")
    for key in ("min_distance", "footprint", "sensing_range"):
        data["safety"].pop(key)
    plain = folder / "without-layer.yaml"
    plain.write_text(yaml.safe_dump(data))
    return {"A": plain, "B": layer}


def run(scenario: Path, out: Path, duration: float, domain: int, speed: float = 0.0) -> dict:
    """One lockstep run (``speed`` 0) or one at ``speed`` x real time, its pace required (its
    late steps counted, the run degraded past 1 %, not failed)."""
    pace = ["--require-pace", "--allow-degraded"] if speed > 0 else []
    result = subprocess.run(
        [CMAS, "run", "--scenario", str(scenario), "--out", str(out), "--speed", f"{speed:g}", *pace,
         "--layout", "one-process", "--duration", str(duration), "--progress", "off", "--no-viz",
         "--domain-id", str(domain)],
        capture_output=True, text=True, timeout=1800,
    )  # fmt: skip
    if result.returncode != 0:
        raise SystemExit(f"cmas run {scenario.name} failed ({result.returncode}):\n{result.stderr[-2000:]}")
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    health = metrics["health"]
    return {
        "cpu_s_per_sim_s": metrics["runtime"]["nodes_cpu_s"] / metrics["duration"],
        "late_fraction": health["late_steps"] / max(health["control_steps"], 1),
        "safety": metrics.get("safety", {}),
        "load": os.getloadavg()[0],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=25)
    parser.add_argument("--duration", type=float, default=20.0, help="simulated s of each run")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--radius", type=float, default=4.0, help="the reference circle's radius (m); 10 for 50 robots")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "23")))
    parser.add_argument("--write", help="Markdown file whose section to replace (docs/benchmarks.md)")
    parser.add_argument(
        "--realtime", action="store_true", help="run at real time (--speed 1) and count late steps, not lockstep"
    )
    args = parser.parse_args()
    speed = 1.0 if args.realtime else 0.0
    if args.write and args.realtime:
        parser.error("--write: the section is the lockstep price; a --realtime run is printed only")
    with tempfile.TemporaryDirectory(prefix="cmas-team-layer-") as tmp:
        folder = Path(tmp)
        scenarios = variants(folder, args.robots, args.radius)
        rows = []
        for k in range(args.rounds):
            order = ("A", "B") if k % 2 == 0 else ("B", "A")
            row = {
                name: run(scenarios[name], folder / f"{name}{k}", args.duration, args.domain_id, speed)
                for name in order
            }
            row["ratio"] = row["B"]["cpu_s_per_sim_s"] / row["A"]["cpu_s_per_sim_s"]
            rows.append(row)
            safety = row["B"]["safety"]
            print(
                f"round {k + 1}: A {row['A']['cpu_s_per_sim_s']:.3f}, B {row['B']['cpu_s_per_sim_s']:.3f} CPU s per "
                f"sim s, B/A {row['ratio']:.3f}; B closest {safety.get('min_distance', float('nan')):.3f} m, "
                f"{safety.get('collisions')} collisions; load {row['A']['load']:.1f}/{row['B']['load']:.1f}"
                + (
                    f"; late steps A {100 * row['A']['late_fraction']:.1f} %, B {100 * row['B']['late_fraction']:.1f} %"
                    if args.realtime
                    else ""
                ),
                flush=True,
            )
    ratio = statistics.median(r["ratio"] for r in rows)
    print(f"median B/A over {args.rounds} rounds: {ratio:.3f}")
    if args.write:
        lines = [
            SECTION,
            "",
            f"`.venv/bin/python benchmarks/bench_team_layer.py --robots {args.robots} --duration {args.duration:g} "
            f"--rounds {args.rounds}` ({measured_on()}): {args.robots} robots, one process, lockstep; A the paper "
            "protocol without the filter, B the formation protocol with the observer, every agent's safety filter "
            "and the simulator's range sensor.",
            "",
            "| round | A (CPU s / sim s) | B (CPU s / sim s) | B / A | B closest (m) | B collisions | load (A / B) |",
            "|---|---|---|---|---|---|---|",
        ]
        for k, r in enumerate(rows, 1):
            s = r["B"]["safety"]
            lines.append(
                f"| {k} | {r['A']['cpu_s_per_sim_s']:.3f} | {r['B']['cpu_s_per_sim_s']:.3f} | {r['ratio']:.3f} | "
                f"{s.get('min_distance', float('nan')):.3f} | {s.get('collisions')} | "
                f"{r['A']['load']:.1f} / {r['B']['load']:.1f} |"
            )
        lines += ["", f"Median B / A: **{ratio:.3f}** (target: at most 1.3)."]
        write_section(SECTION, "\n".join(lines) + "\n", Path(args.write))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
