"""Benchmark (not a test): the paper mission as ROS processes, against the bare exchange it stands on.

Each round runs five configurations, in an order that rotates from round to round: the paper
mission through ``scripts/cmas run`` (real time, control at 50 Hz) with the events executor and
with the single-threaded one; the same with /clock at the control rate instead of 10 Hz; its
floor (``floor_nodes.py``: the same lockstep exchange of Odometry and Twist between one process
per robot and a simulator stand-in, recorded by cmas's recorder, with no controller, consensus,
state messages or simulation); and the mission with all its nodes in one process (``cmas run
--one-process``). Latency is measured the same way for all, from the bag; CPU is that of every
process while the clock runs. It reports medians over the rounds. Everything runs in this one
command, so the ratios between configurations are the figures to trust on a shared machine.

    .venv/bin/python benchmarks/bench_runtime.py [--duration 20] [--rounds 3] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

from benchdoc import REPO as ROOT  # noqa: E402
from benchdoc import measured_on, write_section
from cmas_common.resources import share_path  # noqa: E402

SECTION = "## Distributed runtime"
P99_TARGET_MS, CPU_TARGET_PERCENT = 5.0, 50.0  # the targets on this machine, at 50 Hz
ROBOTS, RATE_HZ = 6, 50.0  # the paper mission: a leader and five followers, control at 50 Hz


PAPER = share_path("cmas_tools", "scenarios", "paper.yaml")


def run_once(executor: str, duration: float, domain_id: int, out: Path, *options: str, scenario: Path = PAPER) -> dict:
    """One ``cmas run`` of ``scenario`` with ``executor`` (and ``options``); its figures from metrics.json."""
    env = {**node_env(domain_id), "CMAS_EXECUTOR": executor}
    cmd = [
        str(ROOT / "scripts" / "cmas"),
        "run",
        "--scenario",
        str(scenario),
        "--duration",
        str(duration),
        "--speed",
        "1",
        "--out",
        str(out),
        "--domain-id",
        str(domain_id),
        "--progress",
        "off",
        "--no-viz",
        *options,
    ]
    result = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"bench: the {executor} run {' '.join(options)} failed:\n{result.stdout}\n{result.stderr}")
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    lost = sum(metrics["recording"]["lost"].values()) if metrics["recording"]["lost"] else 0
    return figures(
        metrics["latency"],
        metrics["runtime"]["mission_cpu_percent_of_one_core"],
        lost,
        metrics["runtime"]["mission_cpu_percent_by_process"],
    )


def deliveries_per_step(scenario_path: Path) -> float:
    """Messages delivered (one publisher to one subscriber) per control step of a mission, from
    its graph: each odometry to its agent and the recorder, each command to the simulator and the
    recorder, each state to the recorder and the followers that hear it, the tracking error to the
    recorder, and /clock (every k-th step) to the recorder (and to every agent too under
    ``CMAS_SLOW_PATHS=agent-clock``, the agents' ``use_sim_time`` of before)."""
    from cmas_common.slow_paths import slow_path
    from cmas_tools.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    robots = len(scenario.robot_ids)
    heard = sum(len(f.neighbours) + (1 if f.leader_weight > 0 else 0) for f in scenario.followers)
    clock_share = scenario.clock_rate / scenario.control_rate
    clock_readers = 1 + (robots if slow_path("agent-clock") else 0)
    return 2 * robots + 2 * robots + (robots + heard) + 1 + clock_share * clock_readers


def clock_at_control_rate(folder: Path) -> Path:
    """The paper scenario with /clock at the control rate (one /clock per odometry), written into
    ``folder`` (its package:// file paths hold from anywhere)."""
    import yaml

    data = yaml.safe_load(PAPER.read_text())
    data["rates"]["clock"] = data["rates"]["control"]
    path = folder / "paper-clock-at-control-rate.yaml"
    if not path.exists():
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run_floor(duration: float, domain_id: int, out: Path) -> dict:
    """One floor run (floor_nodes.py: a lockstep source, an echo per robot) recorded by cmas's
    recorder into ``out``; latency from the bag as for the mission, CPU while the source ran."""
    import yaml
    from floor_nodes import robot_names

    from cmas_tools.analysis.run_metrics import command_latency
    from cmas_tools.bag.reader import open_bag
    from cmas_tools.launch.processes import CpuMeter

    out.mkdir(parents=True)
    names = robot_names(ROBOTS)
    params = out / "recorder.yaml"
    params.write_text(
        yaml.safe_dump(
            {
                "/recorder": {
                    "ros__parameters": {
                        "output": str(out / "bag"),
                        "topics": [f"/{r}/{t}" for r in names for t in ("odom", "cmd_vel")],
                    }
                }
            }
        )
    )
    env = node_env(domain_id)
    script = [sys.executable, str(FLOOR_SCRIPT)]
    log = open(out / "nodes.log", "w")  # the nodes' own output, kept out of the benchmark's
    nodes = [subprocess.Popen(script + ["echo", name], env=env, stdout=log, stderr=log) for name in names]
    recorder = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "cmas_tools.bag.recorder_node",
            "--ros-args",
            "-r",
            "__ns:=/",
            "--params-file",
            str(params),
        ],
        env=env,
        stdout=log,
        stderr=log,
    )
    source = subprocess.Popen(
        script + ["source", str(ROBOTS), str(RATE_HZ), str(duration), "--readers", "2"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=log,
        text=True,
    )
    meter = CpuMeter([SimpleNamespace(process=p) for p in [*nodes, recorder, source]])
    marks = {}
    try:
        for line in source.stdout:
            marks[line.strip()] = (time.monotonic(), meter.read())
        source.wait(timeout=30)
        for group in (nodes, [recorder]):  # the recorder last: it records the echoes' last answers
            for p in group:
                p.send_signal(signal.SIGINT)
            for p in group:
                p.wait(timeout=60)
    finally:
        for p in [*nodes, recorder, source]:
            if p.poll() is None:
                p.kill()
                p.wait()
        log.close()
    failed = {" ".join(p.args[-2:]): p.returncode for p in [*nodes, recorder, source] if p.returncode != 0}
    if failed or "started" not in marks or "done" not in marks:
        tail = "\n".join((out / "nodes.log").read_text(errors="replace").splitlines()[-15:])
        sys.exit(f"bench: the floor run failed (exit codes {failed}, marks {sorted(marks)}); its log ends:\n{tail}")
    (t0, c0), (t1, c1) = marks["started"], marks["done"]
    latency = command_latency(open_bag(out / "bag"), names)
    if sorted(latency) != sorted(names):
        sys.exit(f"bench: the floor's bag lacks the odometry or commands of {sorted(set(names) - set(latency))}")
    return figures(latency, 100.0 * (c1 - c0) / (t1 - t0), None)


def node_env(domain_id: int) -> dict:
    """The environment of the benchmark's own node processes: on loopback, on ``domain_id``."""
    return {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(domain_id),
        "CMAS_EXECUTOR": "events",
        "AMENT_PREFIX_PATH": os.environ.get("AMENT_PREFIX_PATH") or sys.prefix,
    }


def figures(latency: dict, cpu: float, lost, cpu_by_process: dict | None = None) -> dict:
    """One run's figures: per-robot p50 and p99 (ms), CPU (% of one core, in all and by process),
    messages lost (or None)."""
    return {
        "p50": {r: v["p50_ms"] for r, v in latency.items()},
        "p99": {r: v["p99_ms"] for r, v in latency.items()},
        "cpu": cpu,
        "lost": lost,
        "cpu_by_process": cpu_by_process or {},
    }


FLOOR_SCRIPT = Path(__file__).with_name("floor_nodes.py")
EVENTS, SINGLE, CLOCK_EVERY_STEP, FLOOR, ONE_PROCESS = (
    "mission, events executor",
    "mission, single-threaded",
    "mission, /clock at 50 Hz (every control step)",
    "floor: same exchange, no cmas logic",
    "mission, one process (--one-process)",
)
CONFIGS = {
    EVENTS: lambda d, dom, tmp, r: run_once("events", d, dom, tmp / f"events-{r}"),
    SINGLE: lambda d, dom, tmp, r: run_once("single", d, dom, tmp / f"single-{r}"),
    CLOCK_EVERY_STEP: lambda d, dom, tmp, r: run_once(
        "events", d, dom, tmp / f"clock-{r}", scenario=clock_at_control_rate(tmp)
    ),
    FLOOR: lambda d, dom, tmp, r: run_floor(d, dom, tmp / f"floor-{r}"),
    ONE_PROCESS: lambda d, dom, tmp, r: run_once("events", d, dom, tmp / f"one-process-{r}", "--one-process"),
}


def summary_table(rounds: dict[str, list[dict]]) -> str:
    """One line per configuration: each round's worst and median robot p99, medians, CPU."""
    med = statistics.median
    lines = [
        "| configuration | worst robot's p99, each round [ms] | median robot's p99, each round [ms] "
        "| best robot's p99, median [ms] | worst robot's p50, median [ms] | CPU, median [% of one core] | lost messages |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, runs in rounds.items():
        worst = ", ".join(f"{max(f['p99'].values()):.1f}" for f in runs)
        typical = ", ".join(f"{med(f['p99'].values()):.1f}" for f in runs)
        best = med(min(f["p99"].values()) for f in runs)
        p50 = med(max(f["p50"].values()) for f in runs)
        lost = "not counted" if runs[0]["lost"] is None else str(sum(f["lost"] for f in runs))
        lines.append(
            f"| {name} | {worst} | {typical} | {best:.1f} | {p50:.2f} | {med(f['cpu'] for f in runs):.1f} | {lost} |"
        )
    return "\n".join(lines)


def robot_table(rounds: dict[str, list[dict]], names: list[str]) -> str:
    """Per robot of the mission: p50 and p99 medians over the rounds, for each executor."""
    med = statistics.median
    robots = list(rounds[names[0]][0]["p99"])
    lines = [
        "| robot | " + " | ".join(f"{n} p50 [ms] | {n} p99 [ms]" for n in names) + " |",
        "|---|" + "---|---|" * len(names),
    ]
    for r in robots:
        cells = []
        for n in names:
            cells += [f"{med(f['p50'][r] for f in rounds[n]):.2f}", f"{med(f['p99'][r] for f in rounds[n]):.2f}"]
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def process_table(rounds: dict[str, list[dict]], names: list[str]) -> str:
    """Per process of the mission: CPU (% of one core), median over the rounds, for each configuration."""
    med = statistics.median
    processes = list(rounds[names[0]][0]["cpu_by_process"])
    lines = ["| process | " + " | ".join(f"{n} [% of one core]" for n in names) + " |", "|---|" + "---|" * len(names)]
    for proc in processes:
        lines.append(
            f"| {proc} | "
            + " | ".join(f"{med(f['cpu_by_process'][proc] for f in rounds[n]):.1f}" for n in names)
            + " |"
        )
    return "\n".join(lines)


def against(value: float, target: float) -> str:
    """ "under", "at" or "over" ``target``, judged on ``value`` as printed (one decimal)."""
    shown = round(value, 1)
    return "under" if shown < target else "at" if shown == target else "over"


def verdict(rounds: dict[str, list[dict]]) -> str:
    """What the figures say against the targets, worded from the figures themselves."""
    med = statistics.median
    mission, floor = rounds[EVENTS], rounds[FLOOR]
    worst = med(max(f["p99"].values()) for f in mission)
    cpu = med(f["cpu"] for f in mission)
    floor_worst = med(max(f["p99"].values()) for f in floor)
    text = (
        f"Reading: the mission's worst robot p99 is {worst:.1f} ms (median of the rounds), "
        f"{against(worst, P99_TARGET_MS)} the {P99_TARGET_MS:g} ms target; its CPU, {cpu:.1f} % of one core, is "
        f"{against(cpu, CPU_TARGET_PERCENT)} the {CPU_TARGET_PERCENT:g} % target."
    )
    missed = [f for f in floor if max(f["p99"].values()) >= P99_TARGET_MS]
    if len(missed) == len(floor):
        text += (
            f" The floor, with no cmas logic at all, missed the p99 target too, in every one of its {len(floor)} "
            f"runs (worst robot {min(max(f['p99'].values()) for f in floor):.1f} to "
            f"{max(max(f['p99'].values()) for f in floor):.1f} ms; median robot "
            f"{med(med(f['p99'].values()) for f in floor):.1f} ms at the median): on this machine the target was "
            f"out of reach in these runs before any controller, consensus or simulation ran, and the mission's "
            f"worst p99 is {worst / floor_worst:.2f}x the floor's."
        )
    else:
        text += (
            f" The floor met the p99 target in {len(floor) - len(missed)} of its {len(floor)} runs; the mission's "
            f"worst p99 is {worst / floor_worst:.2f}x the floor's."
        )
    if rounds.get(ONE_PROCESS):
        one = rounds[ONE_PROCESS]
        one_worst, one_cpu = med(max(f["p99"].values()) for f in one), med(f["cpu"] for f in one)
        text += (
            f" The same nodes in one process (`--one-process`, as ROS composition would run them): worst robot "
            f"p99 {one_worst:.1f} ms, {against(one_worst, P99_TARGET_MS)} the target, and {one_cpu:.1f} % of one "
            f"core, {against(one_cpu, CPU_TARGET_PERCENT)} the CPU target ({one_cpu / cpu:.2f}x the CPU of the "
            f"mission as processes)."
        )
    return text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per run (simulated = wall time)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds; each runs every configuration once")
    parser.add_argument("--domain-id", type=int, default=91)
    parser.add_argument("--write", help="Markdown file whose runtime section to replace (e.g. docs/benchmarks.md)")
    args = parser.parse_args()
    rounds: dict[str, list[dict]] = {name: [] for name in CONFIGS}
    names = list(CONFIGS)
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name in names[r % len(names) :] + names[: r % len(names)]:  # rotate: no configuration always goes first
                rounds[name].append(CONFIGS[name](args.duration, args.domain_id, Path(tmp), r))
                print(
                    f"bench: round {r + 1}/{args.rounds}: {name}: worst p99 {max(rounds[name][-1]['p99'].values()):.1f} ms, "
                    f"CPU {rounds[name][-1]['cpu']:.1f} %",
                    file=sys.stderr,
                )
    med = statistics.median
    worst = {n: med(max(f["p99"].values()) for f in runs) for n, runs in rounds.items()}
    cpu = {n: med(f["cpu"] for f in runs) for n, runs in rounds.items()}
    ratios = (
        f"Ratios of medians, same command: events / single-threaded CPU **{cpu[EVENTS] / cpu[SINGLE]:.2f}x**, "
        f"worst p99 **{worst[EVENTS] / worst[SINGLE]:.2f}x**; mission (events) / floor: worst p99 "
        f"**{worst[EVENTS] / worst[FLOOR]:.2f}x**, CPU **{cpu[EVENTS] / cpu[FLOOR]:.2f}x**; /clock at 10 Hz "
        f"(default) / at 50 Hz: CPU **{cpu[EVENTS] / cpu[CLOCK_EVERY_STEP]:.2f}x**, worst p99 "
        f"**{worst[EVENTS] / worst[CLOCK_EVERY_STEP]:.2f}x**. "
        f"Targets: p99 under {P99_TARGET_MS:g} ms, CPU under {CPU_TARGET_PERCENT:g} % of one core."
    )
    mission_deliveries, floor_deliveries = (
        deliveries_per_step(PAPER),
        4 * ROBOTS,
    )  # floor: Odometry and Twist, each to 2
    ratios += (
        f"\n\nMessages delivered per control step (publisher to subscriber, from the graph: "
        f"`deliveries_per_step`): mission {mission_deliveries:.1f}, floor {floor_deliveries}, "
        f"**{mission_deliveries / floor_deliveries:.2f}x**, against a CPU ratio of "
        f"**{cpu[EVENTS] / cpu[FLOOR]:.2f}x**"
    )
    extra = (cpu[EVENTS] / cpu[FLOOR]) / (mission_deliveries / floor_deliveries)
    ratios += (
        ": within 15 %, the mission costs what it delivers at the floor's price per delivery (that price: "
        '"Cost of one delivered message" below).'
        if abs(extra - 1) < 0.15
        else f": the mission costs {extra:.2f}x the floor's price per delivery."
    )
    section = (
        f"{SECTION}\n\n{measured_on()}. "
        f"{args.rounds} rounds of {args.duration:g} s; each round runs every configuration once, the order "
        f"rotating from round to round. Command:\n\n```\n"
        f".venv/bin/python benchmarks/bench_runtime.py --duration {args.duration:g} --rounds {args.rounds}\n```\n\n"
        f"- **mission**: the paper mission as `cmas run` starts it (1 simulator, 1 leader, 5 followers, 1 recorder: "
        f"8 processes; the optional viz node off), real time, control and odometry at {RATE_HZ:g} Hz, "
        f"/clock at 10 Hz (the scenario's `rates.clock`; the /clock-at-50-Hz runs set it to the control rate).\n"
        f"- **floor** (`benchmarks/floor_nodes.py`): the same 8 processes' skeleton with no cmas logic: a source "
        f"that, like the simulator, publishes {ROBOTS} Odometry each period and waits for every answer; "
        f"{ROBOTS} echoes that answer each with a Twist; cmas's recorder on those 12 topics. No controller, "
        f"consensus, state or tracking-error messages, /clock or physics. Same QoS, executor (events) and spin loop.\n"
        f"- **one process**: `cmas run --one-process`, the mission's very nodes and parameters, recorder "
        f"included, as nodes of one process on one events executor (as ROS composition would run them).\n"
        f"- Latency, for all: each robot's cmd_vel send time minus the send time of the odometry it answers, from the "
        f"bag (DDS source timestamps, one clock; `cmas_tools.analysis.run_metrics.command_latency`). CPU: user + system time of "
        f"every process (from /proc) while the clock (mission) or the source (floor) runs.\n\n"
        f"{summary_table(rounds)}\n\n{ratios}\n\n{verdict(rounds)}\n\nPer robot, mission (medians over the rounds):\n\n"
        f"{robot_table(rounds, [EVENTS, SINGLE])}\n\nCPU by process, mission (medians over the rounds):\n\n"
        f"{process_table(rounds, [EVENTS, CLOCK_EVERY_STEP, SINGLE])}\n"
    )
    print(section)
    if args.write:
        write_section(SECTION, section, ROOT / args.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
