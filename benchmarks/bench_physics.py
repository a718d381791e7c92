"""Benchmark (not a test): the MuJoCo Burger backend against the kinematic one, in one command.

1. **Open loop** (no ROS): the same commands, from rest, to the MuJoCo team and to the unicycle
   (:func:`cmas_sim.kinematics.rk4_step`) at the simulator's 200 Hz physics step: straight lines,
   turns on the spot, an arc, and the paper's circle (0.2 m/s, 0.1 rad/s, one lap) at low speed;
   the gap between the two at the end and at worst, and how far the encoder odometry drifted.
2. **Closed loop**: the paper mission with the Burger's limits (``paper-limited``, one lap; and
   ``paper-burger``, the same with the drives' accelerations) through ``scripts/cmas run --speed 0``
   on each backend, for the bounded convex leader and the tuned Kanayama one: the leader's RMS by
   its odometry (and, on MuJoCo, by its true pose), the ratio to the kinematic run, the drift.
3. **Cost**: one control step (four physics steps) of the backend alone for the paper team and for
   50 robots, and the paper mission at real time (``--speed 1``, a process per node) on each
   backend: the simulator process's CPU, its late steps and the real-time factor.

    .venv/bin/python benchmarks/bench_physics.py [--duration 62.83] [--paced 15] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchdoc import REPO, measured_on, write_section
from cmas_common.resources import share_path
from cmas_sim.backends import make_team
from cmas_sim.kinematics import rk4_step

SECTION = "## The physics backend (MuJoCo Burger) against the kinematic one"
DT = 0.005  # the scenarios' physics step (200 Hz)
SCENARIOS = share_path("cmas_tools", "scenarios")
#: the closed loop's missions: the Burger's limits, without and with its drives' accelerations
CLOSED_LOOP = ("paper-limited", "paper-burger")
#: (name, v m/s, omega rad/s, seconds) driven from rest, held
OPEN_LOOP = [
    ("straight, 0.10 m/s", 0.10, 0.0, 10.0),
    ("straight, 0.22 m/s (v_max)", 0.22, 0.0, 10.0),
    ("on the spot, 1 rad/s, one turn", 0.0, 1.0, 2 * math.pi),
    ("on the spot, 2.84 rad/s (omega_max), one turn", 0.0, 2.84, 2 * math.pi / 2.84),
    ("arc, 0.1 m/s at 0.5 rad/s, one turn", 0.1, 0.5, 2 * math.pi / 0.5),
    ("the paper's circle, 0.2 m/s at 0.1 rad/s, one lap", 0.2, 0.1, 2 * math.pi / 0.1),
]


def open_loop(v: float, omega: float, seconds: float) -> dict:
    """One command held from rest on both backends: the gaps (m, rad) and the encoders' drift."""
    physics, unicycle = make_team("mujoco", np.zeros((1, 3)), DT), np.zeros((1, 3))
    worst = 0.0
    for _ in range(round(seconds / DT)):
        physics.step(np.array([v]), np.array([omega]))
        unicycle = rk4_step(unicycle, v, omega, DT)
        worst = max(worst, float(np.hypot(*(physics.poses[0, :2] - unicycle[0, :2]))))
    gap = physics.poses[0] - unicycle[0]
    drift = physics.odometry.poses[0] - physics.poses[0]
    return {
        "final_gap": float(np.hypot(*gap[:2])),
        "max_gap": worst,
        "heading_gap": float(gap[2]),
        "turned": float(omega * seconds),
        "drift": float(np.hypot(*drift[:2])),
        "heading_drift": float(drift[2]),
    }


def step_cost(simulator: str, robots: int, steps: int = 500) -> float:
    """µs of CPU per control step (4 physics steps) of the backend alone for ``robots`` robots."""
    poses = np.column_stack([np.arange(robots) * 0.5, np.zeros(robots), np.zeros(robots)])
    team = make_team(simulator, poses, DT)
    v, omega = np.full(robots, 0.15), np.full(robots, 0.3)
    start = time.process_time()
    for _ in range(steps * 4):
        team.step(v, omega)
    return 1e6 * (time.process_time() - start) / steps


def mission(
    scenario: str, simulator: str, controller: str, duration: float, speed: float, domain_id: int, out: Path
) -> dict:
    """One ``cmas run`` of a shipped Burger mission; what its metrics and simulator say."""
    layout = ["--layout", "one-process"] if speed == 0 else []
    path = SCENARIOS / f"{scenario}.yaml"
    command = [str(REPO / "scripts" / "cmas"), "run", "--scenario", str(path), "--simulator", simulator]
    command += ["--controller", controller, "--duration", str(duration), "--speed", str(speed), "--out", str(out)]
    command += ["--domain-id", str(domain_id), "--progress", "off", "--no-viz", *layout]
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id)}
    result = subprocess.run(command, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"bench: the {simulator} {controller} run failed:\n{result.stdout}\n{result.stderr}")
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    stats = json.loads((out / "stats" / "simulator.json").read_text())
    by_process = metrics["runtime"].get("mission_cpu_percent_by_process", {})
    return {
        "rms": (metrics["leader"]["rms_x"], metrics["leader"]["rms_y"]),
        "second_half": (metrics["leader"]["rms_x_second_half"], metrics["leader"]["rms_y_second_half"]),
        "true": metrics.get("simulator", {}).get("leader_true"),
        "drift": metrics.get("simulator", {}).get("odometry_drift"),
        "late": stats["late_steps"],
        "steps": stats["control_steps"],
        "rtf": stats["real_time_factor"],
        "sim_cpu": by_process.get("simulator"),
    }


def open_loop_table() -> list[str]:
    lines = [
        "| command, from rest | gap at the end (mm) | worst gap (mm) | heading gap (mrad) | encoder drift (mm) "
        "| heading drift (mrad) |",
        "|---|---|---|---|---|---|",
    ]
    for name, v, omega, seconds in OPEN_LOOP:
        r = open_loop(v, omega, seconds)
        lines.append(
            f"| {name} | {1e3 * r['final_gap']:.1f} | {1e3 * r['max_gap']:.1f} | {1e3 * r['heading_gap']:+.1f} "
            f"| {1e3 * r['drift']:.1f} | {1e3 * r['heading_drift']:+.1f} |"
        )
    return lines


def closed_loop_table(duration: float, domain_id: int, tmp: Path) -> list[str]:
    lines = [
        "| scenario | leader | backend | RMS x (m) | RMS y (m) | RMS x, y by the true pose (m) | ratio to kinematic (x, y) "
        "| second half: RMS x by odometry, by the true pose (m) | the leader's drift at the end, at worst (mm) "
        "| its heading drift at the end (mrad) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario, controller in itertools.product(CLOSED_LOOP, ("convex", "kanayama")):
        runs = {
            s: mission(scenario, s, controller, duration, 0.0, domain_id, tmp / f"{scenario}-{controller}-{s}")
            for s in ("kinematic", "mujoco")
        }
        base = runs["kinematic"]["rms"]
        for simulator, r in runs.items():
            true = f"{r['true']['rms_x']:.4f}, {r['true']['rms_y']:.4f}" if r["true"] else "(the same)"
            ratio = f"{r['rms'][0] / base[0]:.3f}, {r['rms'][1] / base[1]:.3f}"
            lead = (r["drift"] or {}).get("leader")
            drift = f"{1e3 * lead['final']:.1f}, {1e3 * lead['max']:.1f}" if lead else "0"
            heading = f"{1e3 * lead['heading_final']:+.1f}" if lead else "0"
            half = f"{r['second_half'][0]:.4f}, " + (
                f"{r['true']['rms_x_second_half']:.4f}" if r["true"] else "the same"
            )
            lines.append(
                f"| {scenario} | {controller} | {simulator} | {r['rms'][0]:.4f} | {r['rms'][1]:.4f} | {true} | {ratio} | {half} "
                f"| {drift} | {heading} |"
            )
    return lines


def cost_table(paced: float, domain_id: int, tmp: Path) -> list[str]:
    lines = [
        "| backend | one control step, 6 robots (µs) | 50 robots (µs) | paced run: simulator CPU (% of a core) "
        "| late steps | real-time factor |",
        "|---|---|---|---|---|---|",
    ]
    for simulator in ("kinematic", "mujoco"):
        small, large = step_cost(simulator, 6), step_cost(simulator, 50, steps=100)
        r = mission("paper-limited", simulator, "convex", paced, 1.0, domain_id, tmp / f"paced-{simulator}")
        cpu = "n/a" if r["sim_cpu"] is None else f"{r['sim_cpu']:.1f}"
        lines.append(
            f"| {simulator} | {small:.0f} | {large:.0f} | {cpu} | {r['late']} of {r['steps']} | {r['rtf']:.3f} |"
        )
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=62.83, help="the closed-loop missions' s (one lap)")
    parser.add_argument("--paced", type=float, default=15.0, help="the real-time runs' s")
    parser.add_argument("--domain-id", type=int, default=79)
    parser.add_argument("--write", type=Path, help="put the section into this Markdown file")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-physics-") as tmp:
        opened = open_loop_table()
        closed = closed_loop_table(args.duration, args.domain_id, Path(tmp))
        cost = cost_table(args.paced, args.domain_id, Path(tmp))
    command = "`.venv/bin/python benchmarks/bench_physics.py" + (" --write docs/benchmarks.md`" if args.write else "`")
    text = "\n".join(
        [
            SECTION,
            "",
            f"{command} ({measured_on()}; load {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end). "
            "The MuJoCo team is cmas_sim.mujoco_robots (docs/physics.md); physics at 200 Hz, control at 50 Hz.",
            "",
            "Open loop: one command held from rest, MuJoCo against the unicycle.",
            "",
            *opened,
            "",
            f"Closed loop: `paper-limited` (Burger limits) and `paper-burger` (the same, and the drives ramp at "
            f"2.5 m/s², 3.2 rad/s²), {args.duration:g} s, `cmas run --speed 0 --one-process`.",
            "",
            *closed,
            "",
            f"Cost: the backend alone per control step (CPU), and `paper-limited` at `--speed 1`, {args.paced:g} s, "
            "a process per node.",
            "",
            *cost,
            "",
        ]
    )
    print(text)
    if args.write:
        write_section(SECTION, text, args.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
