"""Benchmark (not a test): the paper mission as ROS processes, single-threaded vs events executor.

For each executor it runs ``scripts/cmas run`` on the paper scenario in real time (speed 1,
control at 50 Hz) for ``--duration`` simulated seconds and reads the run's ``metrics.json``:
odometry-to-cmd_vel latency p50/p99 per robot (publishers' send times, from the bag) and the CPU
time of all node processes over the run's wall time (percent of one core). Both runs happen in
this one command, so the ratio between them is the figure to trust on a shared machine.

    .venv/bin/python benchmarks/bench_runtime.py [--duration 30] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchdoc import REPO as ROOT, cpu_model, write_section  # noqa: E402

SECTION = "## Distributed runtime"


def run_once(executor: str, duration: float, domain_id: int, folder: Path) -> dict:
    out = folder / f"run-{executor}"
    env = {**os.environ, "CMAS_EXECUTOR": executor, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    cmd = [str(ROOT / "scripts" / "cmas"), "run", "--scenario", str(ROOT / "scenarios" / "paper.yaml"),
           "--duration", str(duration), "--speed", "1", "--out", str(out), "--domain-id", str(domain_id),
           "--progress", "off", "--no-viz"]
    result = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"bench: {executor} run failed:\n{result.stdout}\n{result.stderr}")
    return json.loads((out / "bag" / "metrics.json").read_text())


def table(results: dict[str, dict]) -> str:
    robots = list(next(iter(results.values()))["latency"])
    lines = ["| robot | " + " | ".join(f"{e} p50 [ms] | {e} p99 [ms]" for e in results) + " |",
             "|---|" + "---|---|" * len(results)]
    for r in robots:
        cells = []
        for m in results.values():
            lat = m["latency"][r]
            cells += [f"{lat['p50_ms']:.2f}", f"{lat['p99_ms']:.2f}"]
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    worst = {e: max(m["latency"][r]["p99_ms"] for r in robots) for e, m in results.items()}
    cpu = {e: m["runtime"]["mission_cpu_percent_of_one_core"] for e, m in results.items()}
    cpu_all = {e: m["runtime"]["nodes_cpu_percent_of_one_core"] for e, m in results.items()}
    lines += ["", "| executor | worst p99 [ms] | CPU of all nodes during the mission [% of one core] | same, whole run with start-up [%] | lost messages |",
              "|---|---|---|---|---|"]
    for e, m in results.items():
        lost = sum(m["recording"]["lost"].values()) if m["recording"]["lost"] else 0
        lines.append(f"| {e} | {worst[e]:.2f} | {cpu[e]:.1f} | {cpu_all[e]:.1f} | {lost} |")
    if "single" in results and "events" in results:
        lines += ["", f"events / single: CPU **{cpu['events'] / cpu['single']:.2f}x**, worst p99 "
                      f"**{worst['events'] / worst['single']:.2f}x** (targets: p99 under 5 ms, CPU under 50 % of one core)."]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=30.0, help="simulated (= wall) seconds per run")
    parser.add_argument("--domain-id", type=int, default=91)
    parser.add_argument("--write", help="Markdown file whose runtime section to replace (e.g. docs/benchmarks.md)")
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for executor in ("single", "events"):
            results[executor] = run_once(executor, args.duration, args.domain_id, Path(tmp))
    body = table(results)
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    section = (f"{SECTION}\n\nMeasured {stamp} on {os.cpu_count()} cores ({cpu_model()}), shared with other work; "
               f"the paper mission (1 simulator, 1 leader, 5 followers, 1 recorder: 8 processes; the optional viz node off), real time, "
               f"control and odometry at 50 Hz, {args.duration:g} s per executor. Command:\n\n```\n"
               f".venv/bin/python benchmarks/bench_runtime.py --duration {args.duration:g}\n```\n\n"
               f"Latency: each robot's cmd_vel send time minus the send time of the odometry it answers "
               f"(one clock). CPU: user + system time of every node process (from /proc) between the clock's start and the "
               f"simulator's end, over that wall time; the whole-run figure adds imports, discovery and shutdown.\n\n{body}\n")
    print(section)
    if args.write:
        write_section(SECTION, section, ROOT / args.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
