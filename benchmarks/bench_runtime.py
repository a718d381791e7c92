"""Benchmark (not a test): the paper mission as ROS processes, against the bare exchange it stands on.

Each round runs, in turn: the paper mission through ``scripts/cmas run`` (real time, control at
50 Hz) with the events executor and with the single-threaded one, then the latency floor of
``floor_nodes.py`` (the same processes' message exchange with no cmas logic), without and with a
recorder-like sink. It reports odometry-to-cmd_vel latency p50/p99 per robot and the CPU of all
processes (percent of one core), as medians over the rounds. Everything runs in this one command,
so the ratios between configurations are the figures to trust on a shared machine.

    .venv/bin/python benchmarks/bench_runtime.py [--duration 20] [--rounds 3] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchdoc import REPO as ROOT, cpu_model, write_section  # noqa: E402

SECTION = "## Distributed runtime"


def run_once(executor: str, duration: float, domain_id: int, out: Path) -> dict:
    """One ``cmas run`` of the paper mission with ``executor``; its metrics.json."""
    env = {**os.environ, "CMAS_EXECUTOR": executor, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    cmd = [str(ROOT / "scripts" / "cmas"), "run", "--scenario", str(ROOT / "scenarios" / "paper.yaml"),
           "--duration", str(duration), "--speed", "1", "--out", str(out), "--domain-id", str(domain_id),
           "--progress", "off", "--no-viz"]
    result = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"bench: {executor} run failed:\n{result.stdout}\n{result.stderr}")
    return json.loads((out / "bag" / "metrics.json").read_text())


FLOOR_SCRIPT = Path(__file__).with_name("floor_nodes.py")


def run_floor(duration: float, domain_id: int, folder: Path, with_sink: bool, robots: int = 6, rate: float = 50.0) -> dict:
    """The bare exchange (floor_nodes.py): a source, one echo per robot, optionally a sink.
    Returns the echoes' p50/p99 (ms) and the CPU of all its processes while the source ran."""
    from types import SimpleNamespace

    from cmas_sim.run_cli import nodes_cpu_seconds

    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id)}
    py = [sys.executable, str(FLOOR_SCRIPT)]
    names = [f"robot_{i}" for i in range(robots)]
    outs = [folder / f"floor-{name}.json" for name in names]
    procs = [subprocess.Popen(py + ["echo", name, str(out)], env=env) for name, out in zip(names, outs)]
    if with_sink:
        procs.append(subprocess.Popen(py + ["sink", str(robots)], env=env))
    source = subprocess.Popen(py + ["source", str(robots), str(rate), str(duration), "--readers", "2" if with_sink else "1"],
                              env=env, stdout=subprocess.PIPE, text=True)
    everyone = [SimpleNamespace(process=p) for p in procs + [source]]
    marks = {}
    for line in source.stdout:
        marks[line.strip()] = (time.monotonic(), nodes_cpu_seconds(everyone))
    source.wait()
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait(timeout=30)
    if "started" not in marks or "done" not in marks:
        sys.exit(f"bench: the floor run did not start or finish (marks: {sorted(marks)})")
    (t0, c0), (t1, c1) = marks["started"], marks["done"]
    latency = {name: json.loads(out.read_text()) for name, out in zip(names, outs)}
    return {"latency": latency, "cpu_percent": 100.0 * (c1 - c0) / (t1 - t0)}


CONFIGS = {
    "mission, events executor": lambda d, dom, tmp, r: mission_figures(run_once("events", d, dom, tmp / f"events-{r}")),
    "mission, single-threaded": lambda d, dom, tmp, r: mission_figures(run_once("single", d, dom, tmp / f"single-{r}")),
    "floor: source + 6 echoes": lambda d, dom, tmp, r: floor_figures(run_floor(d, dom, tmp, with_sink=False)),
    "floor + a sink of every topic": lambda d, dom, tmp, r: floor_figures(run_floor(d, dom, tmp, with_sink=True)),
}


def mission_figures(metrics: dict) -> dict:
    lat = metrics["latency"]
    lost = sum(metrics["recording"]["lost"].values()) if metrics["recording"]["lost"] else 0
    return {"p50": {r: v["p50_ms"] for r, v in lat.items()}, "p99": {r: v["p99_ms"] for r, v in lat.items()},
            "cpu": metrics["runtime"]["mission_cpu_percent_of_one_core"], "lost": lost}


def floor_figures(result: dict) -> dict:
    lat = result["latency"]
    return {"p50": {r: v["p50_ms"] for r, v in lat.items()}, "p99": {r: v["p99_ms"] for r, v in lat.items()},
            "cpu": result["cpu_percent"], "lost": None}


def summary_table(rounds: dict[str, list[dict]]) -> str:
    """One line per configuration: worst p99 of each round, medians over the rounds, CPU."""
    med = statistics.median
    lines = ["| configuration | worst robot's p99 per round [ms] | median [ms] | median robot's p99, median [ms] "
             "| worst p50, median [ms] | CPU, median [% of one core] | lost messages |",
             "|---|---|---|---|---|---|---|"]
    for name, runs in rounds.items():
        worst = [max(f["p99"].values()) for f in runs]
        typical = [med(f["p99"].values()) for f in runs]
        p50 = [max(f["p50"].values()) for f in runs]
        lost = "n/a" if runs[0]["lost"] is None else str(sum(f["lost"] for f in runs))
        lines.append(f"| {name} | {', '.join(f'{w:.1f}' for w in worst)} | {med(worst):.1f} | {med(typical):.1f} "
                     f"| {med(p50):.2f} | {med(f['cpu'] for f in runs):.1f} | {lost} |")
    return "\n".join(lines)


def robot_table(rounds: dict[str, list[dict]], names: list[str]) -> str:
    """Per robot of the mission: p50 and p99 medians over the rounds, for each executor."""
    med = statistics.median
    robots = list(rounds[names[0]][0]["p99"])
    lines = ["| robot | " + " | ".join(f"{n} p50 [ms] | {n} p99 [ms]" for n in names) + " |",
             "|---|" + "---|---|" * len(names)]
    for r in robots:
        cells = []
        for n in names:
            cells += [f"{med(f['p50'][r] for f in rounds[n]):.2f}", f"{med(f['p99'][r] for f in rounds[n]):.2f}"]
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def verdict(worst, cpu, rounds, events, floor, floor_sink, p99_target=5.0, cpu_target=50.0) -> str:
    """What the figures say against the targets, worded from the figures themselves."""
    floor_worst = [max(f["p99"].values()) for f in rounds[floor] + rounds[floor_sink]]
    lines = [f"Reading: the mission's worst p99 is {worst[events]:.1f} ms (median of the rounds), "
             f"{'within' if worst[events] < p99_target else 'above'} the {p99_target:g} ms target; its CPU is "
             f"{cpu[events]:.1f} % of one core, {'within' if cpu[events] < cpu_target else 'above'} the {cpu_target:g} % target."]
    if min(floor_worst) >= p99_target:
        lines.append(f"The floor, the same exchange with no cmas code at all, has a worst p99 of {min(floor_worst):.1f} to "
                     f"{max(floor_worst):.1f} ms over its {len(floor_worst)} runs: on this machine, in this command, one rclpy "
                     f"process per robot does not answer within {p99_target:g} ms at the 99th percentile even with nothing "
                     f"to compute, so the p99 target cannot be met here by any rclpy design of that shape.")
    else:
        lines.append(f"The floor's worst p99 spans {min(floor_worst):.1f} to {max(floor_worst):.1f} ms over its "
                     f"{len(floor_worst)} runs.")
    return " ".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per run (simulated = wall time)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds; each runs every configuration once, interleaved")
    parser.add_argument("--domain-id", type=int, default=91)
    parser.add_argument("--write", help="Markdown file whose runtime section to replace (e.g. docs/benchmarks.md)")
    args = parser.parse_args()
    rounds: dict[str, list[dict]] = {name: [] for name in CONFIGS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name, run in CONFIGS.items():
                rounds[name].append(run(args.duration, args.domain_id, Path(tmp), r))
                print(f"bench: round {r + 1}/{args.rounds}: {name}: worst p99 {max(rounds[name][-1]['p99'].values()):.1f} ms, "
                      f"CPU {rounds[name][-1]['cpu']:.1f} %", file=sys.stderr)
    med = statistics.median
    worst = {n: med(max(f["p99"].values()) for f in runs) for n, runs in rounds.items()}
    cpu = {n: med(f["cpu"] for f in runs) for n, runs in rounds.items()}
    events, single, floor, floor_sink = CONFIGS
    ratios = (f"Ratios of medians, same command: events / single-threaded CPU **{cpu[events] / cpu[single]:.2f}x**, "
              f"worst p99 **{worst[events] / worst[single]:.2f}x**; mission (events) / floor with sink: worst p99 "
              f"**{worst[events] / worst[floor_sink]:.2f}x**, CPU **{cpu[events] / cpu[floor_sink]:.2f}x**. "
              f"Targets: p99 under 5 ms, CPU under 50 % of one core.")
    reading = verdict(worst, cpu, rounds, events, floor, floor_sink)
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    section = (f"{SECTION}\n\nMeasured {stamp} on {os.cpu_count()} cores ({cpu_model()}), shared with other work. "
               f"{args.rounds} rounds of {args.duration:g} s; each round runs every configuration once, in turn. Command:\n\n```\n"
               f".venv/bin/python benchmarks/bench_runtime.py --duration {args.duration:g} --rounds {args.rounds}\n```\n\n"
               f"- **mission**: the paper mission as `cmas run` starts it (1 simulator, 1 leader, 5 followers, 1 recorder: "
               f"8 processes; the optional viz node off), real time, control and odometry at 50 Hz. Latency: each robot's "
               f"cmd_vel send time minus the send time of the odometry it answers, from the bag (one clock). CPU: user + "
               f"system time of every node process (from /proc) between the clock's start and the simulator's end.\n"
               f"- **floor** (`benchmarks/floor_nodes.py`): the same exchange with no cmas logic, the baseline: one process "
               f"publishes 6 Odometry at 50 Hz, 6 processes answer each with a Twist, with the mission's QoS and executor "
               f"(events); \"+ a sink\" adds one process subscribed to all 12 topics, serialized, as the recorder is. "
               f"Latency measured by each echo (Twist send minus Odometry send).\n\n"
               f"{summary_table(rounds)}\n\n{ratios}\n\n{reading}\n\nPer robot, mission (medians over the rounds):\n\n"
               f"{robot_table(rounds, [events, single])}\n")
    print(section)
    if args.write:
        write_section(SECTION, section, ROOT / args.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
