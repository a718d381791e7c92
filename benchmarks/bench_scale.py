"""Benchmark (not a test): the real-time limit of cmas run, per layout, against the team's size.

For each layout (one-process, per-robot, grouped with ``--processes K``) and each team size N
(robots: the leader and N - 1 followers of a generated binary ``tree``, the paper's graph for N = 6),
it runs ``scripts/cmas run --speed 1`` for ``--duration`` s (control at 50 Hz) and records
whether the run *holds* real time: the mission completes and under 1 % of its control steps are
late (the simulator's ``late_steps``: published more than one control period after their
deadline). It records the CPU of the mission (``metrics.json`` runtime), the memory of every node
process (PSS from ``/proc/<pid>/smaps_rollup``, the largest of a few samples during the mission)
and the discovery time (``cmas run``'s "discovered its peers in X s"). A layout stops at the
first N that fails (that failure is kept as a data point); every attempt is bounded (discovery by
``--startup-timeout``, the whole run by a wall-clock timeout), a timeout is a failure recorded.
On a shared machine a failed real-time attempt that got past discovery is repeated once
(``--retries 0``: not); both are kept, the second decides.
Then, for each N a layout reached, a lockstep run (``--speed 0``, ``--lockstep-duration`` s)
gives the real-time factor (simulated s per wall s, the simulator's ``real_time_factor``).

It writes docs/figures/scale_results.json and .csv and the plot docs/figures/scale_limit.png,
and with ``--write`` the section of docs/benchmarks.md. Machine, date and the load average
(before and after each run) are in the JSON.

``--ab NAME``: instead, an A/B of one optimisation switch in the same command: each round runs
lockstep with ``CMAS_SLOW_PATHS=NAME`` (the old path, the baseline) and without it (the change),
the order alternating, for each ``--ab-sizes`` N; it prints the median ratio of the real-time
factors and of the CPU seconds per simulated second (and, with ``--ab-realtime``, the late-step
fraction at speed 1), and keeps them in docs/figures/scale_ab.json. ``--ab-probe NAME``: the
change is a benchmark probe (``benchmarks/probe``: ``gc-log``) loaded into the node processes, the
baseline today's code.

    .venv/bin/python benchmarks/bench_scale.py [--duration 60] [--sizes 6 12 25 50 100 200]
        [--layouts one-process per-robot grouped] [--processes 2] [--write docs/benchmarks.md]
    .venv/bin/python benchmarks/bench_scale.py --ab runner --ab-sizes 6 50 --rounds 3
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from benchdoc import REPO as ROOT
from benchdoc import cpu_model, measured_on, write_section

SECTION = "## Real-time limit: team size and layout"
FIGURES = ROOT / "docs" / "figures"
LATE_LIMIT = 0.01  # holds real time: under 1 % of the control steps late
LAYOUTS = ("one-process", "per-robot", "grouped")
CMAS = str(ROOT / "scripts" / "cmas")
DISCOVERED = re.compile(r"discovered its peers in ([0-9.]+) s")


def scenario_for(robots: int, folder: Path) -> Path:
    """The generated team of ``robots`` robots (a leader, robots - 1 followers, binary tree)."""
    path = folder / f"tree-{robots}.yaml"
    if not path.exists():
        subprocess.run(
            [CMAS, "scenario", "generate", "--followers", str(robots - 1), "--graph", "tree", "--out", str(path)],
            check=True,
            capture_output=True,
        )
    return path


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc: parent ids)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            children.setdefault(ppid, []).append(int(entry))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def pss_bytes(pids: list[int]) -> int:
    """The summed proportional set size of ``pids`` (shared pages split between their users)."""
    total = 0
    for pid in pids:
        try:
            for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
                if line.startswith("Pss:"):
                    total += int(line.split()[1]) * 1024
                    break
        except OSError:
            continue
    return total


def cmas_run(scenario: Path, out: Path, layout: str, speed: float, duration: float, args, env: dict) -> dict:
    """One ``cmas run``, bounded in wall time; its figures, or the reason it failed."""
    cmd = [CMAS, "run", "--scenario", str(scenario), "--duration", f"{duration:g}", "--speed", f"{speed:g}"]
    cmd += ["--out", str(out), "--domain-id", str(args.domain_id), "--progress", "off", "--no-viz"]
    # the pace is what this benchmark measures: a shortfall is a degraded run, kept (--allow-degraded)
    pace = ["--require-pace"] if speed > 0 else []
    cmd += [*pace, "--allow-degraded", "--startup-timeout", f"{args.startup_timeout:g}", "--layout", layout]
    if layout == "grouped":
        cmd += ["--processes", str(args.processes)]
    wall_budget = args.startup_timeout + (duration / speed if speed > 0 else args.lockstep_timeout) + 90.0
    load_before = os.getloadavg()
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    started = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if DISCOVERED.search(line):
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    pss, processes = 0, 0
    timed_out = False
    while proc.poll() is None:
        if time.monotonic() - t0 > wall_budget:
            timed_out = True
            proc.terminate()  # cmas run stops its nodes and finalizes the bag
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
            break
        if started.is_set() and speed > 0:  # memory while the mission runs, a few samples
            pids = descendants(proc.pid)
            sample = pss_bytes(pids)
            if sample > pss:
                pss, processes = sample, len(pids)
            time.sleep(max(2.0, duration / 6))
        else:
            time.sleep(0.2)
    proc.wait()
    reader.join(timeout=5)
    text = "".join(lines)
    result: dict = {
        "layout": layout,
        "robots": int(scenario.stem.split("-")[1]),
        "speed": speed,
        "duration": duration,
        "wall_s": time.monotonic() - t0,
        "exit": proc.returncode,
        "load_before": [round(v, 2) for v in load_before],
        "load_after": [round(v, 2) for v in os.getloadavg()],
    }
    found = DISCOVERED.search(text)
    result["discovery_s"] = float(found.group(1)) if found else None
    if speed > 0 and pss:
        result["pss_mib"] = pss / 2**20
        result["node_processes"] = processes
    stats, metrics = out / "stats" / "simulator.json", out / "bag" / "metrics.json"
    if timed_out:
        result["failure"] = f"no end within {wall_budget:.0f} s of wall time"
    elif not found:
        result["failure"] = "discovery incomplete: " + " ".join(text.strip().splitlines()[-2:])[-300:]
    if stats.exists():
        sim = json.loads(stats.read_text())
        result.update(
            control_steps=sim["control_steps"],
            late_steps=sim["late_steps"],
            late_fraction=sim["late_steps"] / max(sim["control_steps"], 1),
            max_lag_s=sim["max_lag_s"],
            real_time_factor=sim["real_time_factor"],
            completed=sim["completed"],
        )
    if metrics.exists():
        m = json.loads(metrics.read_text())
        result["status"] = m["status"]
        runtime = m.get("runtime", {})
        if "mission_cpu_percent_of_one_core" in runtime:
            result["cpu_percent"] = runtime["mission_cpu_percent_of_one_core"]
            if result.get("real_time_factor"):  # CPU seconds per simulated second: less load-bound than the factor
                result["cpu_s_per_sim_s"] = result["cpu_percent"] / 100.0 / result["real_time_factor"]
        lost = m.get("recording", {}).get("lost") or {}
        result["lost"] = sum(lost.values())
        latency = m.get("latency") or {}
        if latency:
            result["worst_p99_ms"] = max(v["p99_ms"] for v in latency.values())
    if speed > 0 and (out / "bag").exists():
        result.update(late_by_phase(out / "bag", speed))
    if "failure" not in result and not result.get("completed"):
        result["failure"] = "the mission did not complete: " + " ".join(text.strip().splitlines()[-2:])[-300:]
    if speed > 0 and "failure" not in result:
        result["holds"] = result["late_fraction"] < LATE_LIMIT
        if not result["holds"]:
            result["failure"] = f"{100 * result['late_fraction']:.1f} % of the control steps late"
    else:
        result["holds"] = False if speed > 0 else None
    return result


START_S = 5.0  # simulated seconds counted as the start, where the late steps of a run were seen to gather


def late_by_phase(bag: Path, speed: float) -> dict:
    """Where a real-time run's late steps fall: in the first :data:`START_S` simulated seconds or
    after, from the bag (the leader's odometry: its receive time against its stamp, a step being
    late when it arrives more than a control period behind the first one's pacing)."""
    from cmas_tools.bag.reader import BagError, open_bag, read_messages

    try:
        steps = [
            (m.message.header.stamp.sec + 1e-9 * m.message.header.stamp.nanosec, 1e-9 * m.log_time_ns)
            for m in read_messages(open_bag(bag), ["/leader/odom"])
        ]
    except BagError:
        return {}
    if len(steps) < 2:
        return {}
    period = steps[1][0] - steps[0][0]
    t0, w0 = steps[0]
    lags = [(t, (w - w0) - (t - t0) / speed) for t, w in steps]
    late = [t - t0 for t, lag in lags if lag > period / speed]
    return {
        "late_start": sum(t < START_S for t in late),
        "late_after_start": sum(t >= START_S for t in late),
        "max_lag_after_start_s": max((lag for t, lag in lags if t - t0 >= START_S), default=0.0),
    }


PROBES = Path(__file__).with_name("probe")  # sitecustomize.py: CMAS_PROBE=<name> patches the node processes


def node_env(domain_id: int, slow: str = "", probe: str = "") -> dict:
    """The runs' environment: on loopback, on ``domain_id``; ``slow`` the CMAS_SLOW_PATHS taken
    (the old paths), ``probe`` a benchmark probe loaded into every node process (benchmarks/probe)."""
    env = {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(domain_id),
        "AMENT_PREFIX_PATH": os.environ.get("AMENT_PREFIX_PATH") or sys.prefix,
    }
    for key in ("CMAS_SLOW_PATHS", "CMAS_PROBE"):
        env.pop(key, None)
    if slow:
        env["CMAS_SLOW_PATHS"] = slow
    if probe:
        env["CMAS_PROBE"] = probe
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(PROBES), os.environ.get("PYTHONPATH")]))
    return env


def say(result: dict) -> None:
    what = "real time" if result["speed"] > 0 else "lockstep"
    parts = [f"{result['layout']} N={result['robots']} {what}"]
    if result.get("real_time_factor") is not None:
        parts.append(f"rtf {result['real_time_factor']:.2f}")
    if result.get("late_fraction") is not None and result["speed"] > 0:
        parts.append(f"late {100 * result['late_fraction']:.2f} %")
    if "late_start" in result:
        parts.append(
            f"late steps {result['late_start']} in the first {START_S:g} s, {result['late_after_start']} after"
        )
    for key, unit in (("cpu_percent", "% CPU"), ("pss_mib", "MiB PSS"), ("discovery_s", "s discovery")):
        if result.get(key) is not None:
            parts.append(f"{result[key]:.1f} {unit}")
    if result.get("failure"):
        parts.append(f"FAILED: {result['failure']}")
    parts.append(f"load {result['load_before'][0]:.1f}")
    print("bench: " + ", ".join(parts), file=sys.stderr, flush=True)


def series_of_run(run: dict) -> str:
    """The series a run belongs to (its layout, for a run recorded before series existed)."""
    return run.get("series", run["layout"])


def series_of(layout: str, code: str) -> str:
    """The name of a layout's runs with today's code, or with the code of ``--then``."""
    return layout if code == "today" else f"{layout}, then"


def realtime_attempts(args, folder: Path, layout: str, n: int, env: dict, series: str) -> list[dict]:
    """``--repeats`` real-time runs of N robots, each failed one past discovery tried once more
    (``--retries``): every run kept, ``holds`` on the last of each repeat deciding."""
    runs = []
    for k in range(args.repeats):
        for attempt in range(1 + args.retries):
            run = cmas_run(
                scenario_for(n, folder), folder / f"{series}-{n}-rt{k}-{attempt}", layout, 1.0, args.duration, args, env
            )
            run["series"], run["repeat"] = series, k
            say(run)
            runs.append(run)
            if run["holds"] or run["discovery_s"] is None:
                break
            if attempt < args.retries:
                run["retried"] = True
        if not runs[-1]["holds"]:  # this N failed: its other repeats would not change that
            break
    return runs


def sweep(args, folder: Path) -> list[dict]:
    """For today's code (and with ``--then``, the code of then, in the first layout): every layout's real-time attempts
    (stopping at the first N that fails), then its lockstep runs at every N reached and at
    ``--lockstep-sizes``."""
    results = []
    codes = {"today": node_env(args.domain_id)}
    if args.then:
        codes["then"] = node_env(args.domain_id, slow=args.then)
    for code, env in codes.items():
        for layout in args.layouts if code == "today" else args.layouts[:1]:
            series, reached = series_of(layout, code), []
            for n in args.sizes:
                runs = realtime_attempts(args, folder, layout, n, env, series)
                results += runs
                decided = [r for r in runs if not r.get("retried")]
                if any(r["discovery_s"] is not None for r in decided):
                    reached.append(n)
                if not all(r["holds"] for r in decided):
                    break
            extra = args.lockstep_sizes if code == "today" else []
            for n in sorted(set(reached) | set(extra)):
                out = folder / f"{series}-{n}-ls"
                run = cmas_run(scenario_for(n, folder), out, layout, 0.0, args.lockstep_duration, args, env)
                run["series"] = series
                say(run)
                results.append(run)
    return results


def ab(args, folder: Path) -> list[dict]:
    """Rounds of baseline (CMAS_SLOW_PATHS=name) and change, alternating; lockstep (and real time)."""
    results = []
    variants = {"baseline": node_env(args.domain_id, slow=args.ab or "")}
    variants["change"] = node_env(args.domain_id, probe=args.ab_probe) if args.ab_probe else node_env(args.domain_id)
    for r in range(args.rounds):
        for variant in ["baseline", "change"] if r % 2 == 0 else ["change", "baseline"]:
            env = variants[variant]
            for n in args.ab_sizes:
                for speed in [0.0] + ([1.0] if args.ab_realtime else []):
                    out = folder / f"ab-{r}-{variant}-{n}-{speed:g}"
                    duration = args.lockstep_duration if speed == 0 else args.duration
                    run = cmas_run(scenario_for(n, folder), out, args.ab_layout, speed, duration, args, env)
                    run["variant"] = variant
                    run["round"] = r
                    say(run)
                    results.append(run)
    return results


def ab_summary(results: list[dict], name: str) -> list[dict]:
    rows = []
    for n in sorted({r["robots"] for r in results}):
        for speed in sorted({r["speed"] for r in results}):

            def pick(variant: str, n: int = n, speed: float = speed) -> list[dict]:
                return [r for r in results if r["robots"] == n and r["speed"] == speed and r["variant"] == variant]

            base, change = pick("baseline"), pick("change")
            row = {"switch": name, "robots": n, "speed": speed}
            for key in ("real_time_factor", "cpu_s_per_sim_s", "cpu_percent", "late_fraction"):
                b = [r[key] for r in base if r.get(key) is not None]
                c = [r[key] for r in change if r.get(key) is not None]
                if b and c:
                    row[f"{key}_baseline"] = [round(x, 4) for x in b]
                    row[f"{key}_change"] = [round(x, 4) for x in c]
                    if statistics.median(b) > 0:
                        row[f"{key}_ratio"] = statistics.median(c) / statistics.median(b)
            rows.append(row)
    return rows


def machine() -> dict:
    return {
        "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpus": os.cpu_count(),
        "cpu": cpu_model(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "rmw": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp (default)"),
    }


def write_results(data: dict) -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    (FIGURES / "scale_results.json").write_text(json.dumps(data, indent=1) + "\n")
    keys = ["series", "layout", "robots", "repeat", "speed", "duration", "holds", "late_fraction", "late_start"]
    keys += ["late_after_start", "real_time_factor", "cpu_percent"]
    keys += ["pss_mib", "node_processes", "discovery_s", "lost", "worst_p99_ms", "wall_s", "load_before", "failure"]
    with open(FIGURES / "scale_results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, keys, extrasaction="ignore")
        w.writeheader()
        for r in data["runs"]:
            w.writerow(r)


def plot(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(14, 8))
    colours = {series: f"C{i}" for i, series in enumerate(series_names(runs))}
    panels = [
        (axes[0, 0], 1.0, "late_fraction", 100.0, "late control steps at 50 Hz real time [%]", True),
        (axes[0, 1], 1.0, "cpu_per_robot", 1.0, "mission CPU per robot [% of one core]", False),
        (axes[0, 2], 1.0, "pss_per_robot", 1.0, "memory (PSS) per robot [MiB]", False),
        (axes[1, 0], 1.0, "discovery_s", 1.0, "discovery time [s]", False),
        (axes[1, 1], 0.0, "real_time_factor", 1.0, "lockstep real-time factor [sim s / wall s]", True),
    ]
    runs = [r for r in runs if not r.get("retried")]  # a repeated attempt: the second decides
    for r in runs:
        n = r["robots"]
        if r.get("cpu_percent") is not None:
            r["cpu_per_robot"] = r["cpu_percent"] / n
        if r.get("pss_mib") is not None:
            r["pss_per_robot"] = r["pss_mib"] / n
    for ax, speed, key, scale, label, logy in panels:
        for layout, colour in colours.items():
            pts = sorted(
                (r["robots"], r[key] * scale)
                for r in runs
                if series_of_run(r) == layout and r["speed"] == speed and r.get(key) is not None
            )
            bad = [
                (r["robots"], r[key] * scale)
                for r in runs
                if series_of_run(r) == layout and r["speed"] == speed and r.get(key) is not None and r.get("failure")
            ]
            if pts:
                ax.plot(*zip(*pts), "o-", color=colour, label=layout)
            if bad:
                ax.plot(*zip(*bad), "x", color="k", markersize=10)
        if key == "late_fraction":
            ax.axhline(100 * LATE_LIMIT, color="r", linestyle="--", label="1 % limit")
        if key == "real_time_factor":
            ax.axhline(1.0, color="r", linestyle="--", label="real time")
        ax.set_xscale("log")
        ax.set_xticks(sorted({r["robots"] for r in runs}), [str(n) for n in sorted({r["robots"] for r in runs})])
        ax.minorticks_off()
        if key == "late_fraction":
            ax.set_ylim(bottom=0)
        if logy:
            ax.set_yscale("symlog", linthresh=0.01) if key == "late_fraction" else ax.set_yscale("log")
        ax.set_xlabel("robots N")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    ax = axes[1, 2]
    for layout, colour in colours.items():
        ax.bar(layout, largest_holding(runs, layout), color=colour)
    ax.set_ylabel("largest N holding 50 Hz real time (< 1 % late)")
    fig.suptitle("cmas run: real-time limit by layout (x: a failed attempt)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def series_names(runs: list[dict]) -> list[str]:
    """The series of the runs (layout, and code if a ``--then`` sweep ran), in the order run."""
    return list(dict.fromkeys(series_of_run(r) for r in runs))


def largest_holding(runs: list[dict], series: str) -> int:
    """The largest N of ``series`` whose every real-time run (each repeat's deciding one) held."""
    decided = [r for r in runs if series_of_run(r) == series and r["speed"] > 0 and not r.get("retried")]
    return max(
        (n for n in {r["robots"] for r in decided} if all(r["holds"] for r in decided if r["robots"] == n)), default=0
    )


def table(runs: list[dict]) -> str:
    lines = [
        "| series | N | real time: late steps [%] (first 5 s / after) | holds | CPU [% of one core] (per robot) | PSS [MiB] (per robot) | discovery [s] | lockstep real-time factor (lost) | load (1 min) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for series in series_names(runs):
        mine = [r for r in runs if series_of_run(r) == series and not r.get("retried")]
        lockstep = {r["robots"]: r for r in mine if r["speed"] == 0}
        for n in sorted({r["robots"] for r in mine}):
            realtime = [r for r in mine if r["robots"] == n and r["speed"] > 0] or [{}]
            for k, r in enumerate(realtime):
                lock = lockstep.get(n, {}) if k == 0 else {}
                lines.append(f"| {series} | {n} | " + " | ".join(_cells(r, lock, n)) + " |")
    return "\n".join(lines)


def _cells(r: dict, lock: dict, n: int) -> list[str]:
    """A table row's cells after the series and N: a real-time run ``r`` (or {}) and the lockstep run ``lock`` (or {})."""
    late = "-"
    if r.get("late_fraction") is not None:
        late = f"{100 * r['late_fraction']:.2f}"
        if "late_start" in r:
            late += f" ({r['late_start']} / {r['late_after_start']})"
    holds = ("yes" if r.get("holds") else f"no ({r.get('failure', '')})") if r else "-"
    cpu = f"{r['cpu_percent']:.0f} ({r['cpu_percent'] / n:.2f})" if r.get("cpu_percent") is not None else "-"
    pss = f"{r['pss_mib']:.0f} ({r['pss_mib'] / n:.1f})" if r.get("pss_mib") else "-"
    disc = f"{r['discovery_s']:.1f}" if r.get("discovery_s") is not None else "-"
    factor = "-"
    if lock.get("real_time_factor"):
        factor = f"{lock['real_time_factor']:.2f}x ({lock.get('lost', '?')})"
    elif lock.get("failure"):
        factor = f"failed: {lock['failure']}"
    load = (r or lock).get("load_before", [float("nan")])[0]
    return [late, holds, cpu, pss, disc, factor, f"{load:.1f}"]


def method(args) -> str:
    """What the table's figures are, for the section under it."""
    then = (
        f" A series marked *then* is the same sweep with `CMAS_SLOW_PATHS={args.then}`: the paths the"
        " speed-ups replaced, the code of before them, run in the same command."
        if args.then
        else ""
    )
    return (
        "N robots: a leader and N - 1 followers on the generated binary `tree` (`cmas scenario generate"
        " --graph tree`: the paper's graph for N = 6). A series stops at the first N that fails (kept, with"
        " a cross in the plot); a failed attempt that got past discovery is repeated once and the second"
        f" decides; with {args.repeats} run(s) per N, N holds if every one does. Late steps: published more"
        " than a control period behind real time (the simulator's count), split by where they fall (from"
        f" the bag: the first {START_S:g} simulated s, or after). CPU: every node process's user + system time"
        " over the mission (`metrics.json` runtime); PSS: every node process's, the largest of the samples"
        " during the mission (`/proc/<pid>/smaps_rollup`); discovery: `cmas run`'s \"discovered its peers"
        " in\" (start of `cmas run` to the clock's start); lockstep: `--speed 0`,"
        f" {args.lockstep_duration:g} s, the simulator's `real_time_factor`, and the messages the bag lost"
        " (`metrics.json` recording). The load (1 min) is the machine's before each run; every run's"
        " figures are in `docs/figures/scale_results.json` and `.csv`." + then
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated = wall seconds of each real-time run")
    parser.add_argument("--sizes", type=int, nargs="+", default=[6, 12, 25, 50, 100, 200], help="robots N")
    parser.add_argument("--layouts", nargs="+", default=list(LAYOUTS), choices=LAYOUTS)
    parser.add_argument("--processes", type=int, default=2, help="K of the grouped layout (default 2: the cores)")
    parser.add_argument("--lockstep-duration", type=float, default=10.0, help="simulated s of each lockstep run")
    parser.add_argument("--lockstep-timeout", type=float, default=240.0, help="wall s a lockstep mission may take")
    parser.add_argument("--startup-timeout", type=float, default=90.0, help="wall s allowed for discovery")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "21")))
    parser.add_argument("--retries", type=int, default=1, choices=[0, 1], help="repeat a failed real-time attempt once")
    parser.add_argument("--repeats", type=int, default=1, help="real-time runs per N (it holds if every one does)")
    parser.add_argument("--lockstep-sizes", type=int, nargs="*", default=[], help="lockstep runs at these N too")
    parser.add_argument(
        "--then", help="CMAS_SLOW_PATHS of the code to compare with: its sweep too (the first layout), in the same run"
    )
    parser.add_argument("--write", help="Markdown file whose section to replace (docs/benchmarks.md)")
    parser.add_argument("--ab", help="A/B of one CMAS_SLOW_PATHS switch instead of the sweep")
    parser.add_argument("--ab-probe", help="A/B of a benchmark probe (benchmarks/probe, CMAS_PROBE=NAME) against none")
    parser.add_argument("--ab-sizes", type=int, nargs="+", default=[6, 50])
    parser.add_argument("--ab-layout", default="one-process", choices=LAYOUTS)
    parser.add_argument("--ab-realtime", action="store_true", help="also a real-time run per size and variant")
    parser.add_argument("--rounds", type=int, default=3, help="A/B rounds")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-scale-") as tmp:
        folder = Path(tmp)
        if args.ab or args.ab_probe:
            name = args.ab or f"probe {args.ab_probe}"
            runs = ab(args, folder)
            rows = ab_summary(runs, name)
            print(json.dumps(rows, indent=1))
            FIGURES.mkdir(parents=True, exist_ok=True)
            out = FIGURES / "scale_ab.json"
            previous = json.loads(out.read_text()) if out.exists() else {}
            previous[name] = {"machine": machine(), "command": " ".join(sys.argv), "rows": rows, "runs": runs}
            out.write_text(json.dumps(previous, indent=1) + "\n")
            return 0
        runs = sweep(args, folder)
    data = {"machine": machine(), "command": " ".join(sys.argv[1:]), "late_limit": LATE_LIMIT, "runs": runs}
    write_results(data)
    plot(runs, FIGURES / "scale_limit.png")
    print(table(runs))
    if args.write:
        best = {series: largest_holding(runs, series) for series in series_names(runs)}
        text = (
            f"{SECTION}\n\n{measured_on()}; load average {data['machine']['load_average']}. Command:\n\n```\n"
            f".venv/bin/python benchmarks/bench_scale.py {data['command']}\n```\n\n"
            f"Largest team holding 50 Hz real time (< 1 % late steps, {args.duration:g} s): "
            + ", ".join(
                f"{k} **{v}**" if v else f"{k} **none** of N = {min(args.sizes)} and more" for k, v in best.items()
            )
            + f".\n\n{table(runs)}\n\n![scale](figures/scale_limit.png)\n\n{method(args)}\n"
        )
        write_section(SECTION, text, ROOT / args.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
