"""``cmas compare``: one scenario through the ROS system with each leader controller, side by side.

    cmas compare [--scenario FILE] [--duration S] [--out DIR] [--controllers NAME ...] [--report]
    cmas compare --front [--scenario FILE] [--start START ...] [--out DIR]

``--front`` is the RMS-effort front (:mod:`cmas_tools.analysis.front`): offline, no ROS, the
leader alone; every design of every family (Kanayama on a gain grid, its default and the
scenario's gains; the convex law with the bounded, repaired and Appendix gain files), without
and with a TurtleBot3 Burger's limits (0.22 m/s, 2.84 rad/s), time RMS against peak |v|, peak
|omega| and energy; the non-dominated designs marked, and in words which family holds the front
where. START: ``scenario`` (the scenario's leader pose, the default), ``behind`` (on the reference
5 s behind its start), ``heading-off`` (on the reference's start, heading 0.5 rad off) or
``X,Y,PHI``. Writes ``front.json``, ``front.md`` and ``front_<start>_<limits>.png`` into DIR
(default ``runs/front-<scenario>-<date>``).

Each controller runs as a whole ``cmas run`` (separate processes, recorded; ``--speed 0``, whose
lockstep makes the result independent of the machine's speed), one after the other on one ROS
domain:

- ``repaired``: the convex law with the repaired Theorem 1 gains (``gains/repaired.json``);
- ``bounded``: the convex law with the input-bounded PDC gains (``gains/bounded.json``);
- ``paper-appendix``: the convex law with the paper's Appendix gains (``gains/paper-appendix.json``,
  uncertified: run with ``--allow-uncertified``);
- ``kanayama``: the Kanayama et al. tracking law (the scenario's ``leader.kanayama`` gains).

Every figure comes from each run's bag (:mod:`cmas_tools.analysis.run_metrics`). Writes into DIR (default
``runs/compare-<scenario>-<date>``): ``runs/<controller>/`` (each run folder), ``compare.md`` and
``compare.json`` (the table), ``compare_overlay.png`` (leader paths and position error of every
controller). ``--report`` also writes each run's report (figures, summary) into its bag folder.

Exit codes (:mod:`cmas_tools.usage`): 0 every run finished; 1 bad input (scenario, output folder,
unknown controller); 2 a run failed (the table is still written, with the failure in its row);
130, 143, 129 interrupted by SIGINT, SIGTERM, SIGHUP (the run under way gets the same signal and
is waited for: it finalizes its bag; no table is written).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from cmas_common.actuators import ActuatorLimits
from cmas_common.atomic import write_json_atomic, write_text_atomic
from cmas_tools.analysis.compare_figures import front_figure, write_overlay
from cmas_tools.analysis.front import BURGER, default_designs, describe, equal_budget_table, run_front
from cmas_tools.analysis.tuning import Mission
from cmas_tools.commands.report import make_report
from cmas_tools.commands.run import new_output_folder
from cmas_tools.launch import domains
from cmas_tools.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario
from cmas_tools.signals import SignalInterrupt
from cmas_tools.starts import NAMED_STARTS, start_pose
from cmas_tools.usage import (
    EXIT_NEGATIVE,
    EXIT_OK,
    ArgumentParser,
    UsageError,
    positive_seconds,
    run_subcommand,
)

EXIT_RUN_FAILED = EXIT_NEGATIVE
STOP_GRACE_S = 120.0  # a stopped ``cmas run``: its nodes stop, its recorder drains (up to 30 s), metrics
PAPER_RMS = {"rms_x": 0.0145, "rms_y": 0.0261}

#: controller name -> (extra ``cmas run`` arguments, description)
CONTROLLERS: dict[str, tuple[list[str], str]] = {
    "repaired": (
        ["--controller", "convex", "--gains", "package://cmas_leader/gains/repaired.json"],
        "convex law, repaired Theorem 1 gains (certified)",
    ),
    "bounded": (
        ["--controller", "convex", "--gains", "package://cmas_leader/gains/bounded.json"],
        "convex law, input-bounded PDC gains (local certificate)",
    ),
    "paper-appendix": (
        ["--controller", "convex", "--gains", "package://cmas_leader/gains/paper-appendix.json", "--allow-uncertified"],
        "convex law, the paper's Appendix gains (uncertified)",
    ),
    "kanayama": (["--controller", "kanayama"], "Kanayama et al. (1990) tracking law"),
}


def _joined_starts(argv: list[str]) -> list[str]:
    """``--start -1,0,0`` as ``--start=-1,0,0``: argparse takes a value that starts with ``-`` for
    an option and would only say "expected one argument"."""
    out: list[str] = []
    k = 0
    while k < len(argv):
        if argv[k] == "--start" and k + 1 < len(argv) and re.match(r"-[\d.]", argv[k + 1]):
            out.append(f"--start={argv[k + 1]}")
            k += 2
        else:
            out.append(argv[k])
            k += 1
    return out


def parse_args(argv):
    parser = ArgumentParser(prog="cmas compare", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        help=f"scenario YAML, or the name of a shipped one (default: {DEFAULT_SCENARIO})",
    )
    parser.add_argument("--duration", type=positive_seconds, help="simulated seconds (default: the scenario's)")
    parser.add_argument("--out", help="output folder (default: runs/compare-<scenario>-<date>)")
    parser.add_argument(
        "--controllers",
        nargs="+",
        default=list(CONTROLLERS),
        metavar="NAME",
        help=f"which controllers, in order (default: all: {' '.join(CONTROLLERS)})",
    )
    parser.add_domain_id_argument("of the runs")
    parser.add_argument("--report", action="store_true", help="also write each run's report (figures, summary)")
    parser.add_argument(
        "--timeout", type=positive_seconds, default=1800.0, help="wall seconds allowed per run (default 1800)"
    )
    parser.add_argument("--front", action="store_true", help="the RMS-effort front, offline (no ROS runs)")
    parser.add_argument(
        "--start",
        action="append",
        metavar="START",
        help="with --front: scenario | behind | heading-off | X,Y,PHI (repeatable; default scenario)",
    )
    args = parser.parse_args(_joined_starts(list(argv)))
    if args.start and not args.front:
        raise UsageError("--start: only with --front")
    if args.front and (args.report or args.controllers != list(CONTROLLERS)):
        raise UsageError("--front evaluates every family offline: it takes no --report or --controllers")
    unknown = [c for c in args.controllers if c not in CONTROLLERS]
    if unknown:
        raise UsageError(f"--controllers: unknown {', '.join(unknown)} (known: {', '.join(CONTROLLERS)})")
    return args


def run_command(name: str, scenario: Path, duration: float | None, out: Path, domain_id: int) -> list[str]:
    """The ``cmas run`` command line of one controller's run."""
    command = [
        sys.executable,
        "-m",
        "cmas_tools.cli",
        "run",
        "--scenario",
        str(scenario),
        "--speed",
        "0",
        "--out",
        str(out),
        "--domain-id",
        str(domain_id),
        "--progress",
        "off",
        *CONTROLLERS[name][0],
    ]
    if duration is not None:
        command[6:6] = ["--duration", f"{duration:g}"]
    return command


def _display(command: list[str]) -> str:
    """A command line as a user types it (``cmas run ...``, paths under the working directory
    made relative), for the docs: no path of this machine."""
    cwd = str(Path.cwd()) + "/"
    parts = ["cmas", *command[3:]] if command[1:3] == ["-m", "cmas_tools.cli"] else command
    return " ".join(part.replace(cwd, "") for part in parts)


def run_one(name: str, command: list[str], timeout: float) -> tuple[int, str]:
    """Run one ``cmas run``; return its exit code and its first error line. It runs in a session of
    its own (a Ctrl-C at the terminal reaches this process only): interrupted, this process passes
    the signal on, waits until the run has finalized its bag, and goes on unwinding."""
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")}
    with tempfile.TemporaryFile("w+") as stderr:
        process = subprocess.Popen(
            command,
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            text=True,
            env=env,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            stop_run(process, signal.SIGTERM)
            return 1, f"did not finish within {timeout:g} s"
        except KeyboardInterrupt as exc:
            stop_run(process, exc.signum if isinstance(exc, SignalInterrupt) else signal.SIGINT)
            raise
        stderr.seek(0)
        text = stderr.read()
    errors = [line for line in text.splitlines() if "error" in line.lower()]
    return process.returncode, (errors[0] if errors else text.strip().splitlines()[-1] if text.strip() else "")


def stop_run(process: subprocess.Popen, signum: int) -> None:
    """Send ``signum`` to a ``cmas run`` and wait up to STOP_GRACE_S for it to finish; then kill it."""
    if process.poll() is None:
        process.send_signal(signum)
    try:
        process.wait(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


# -- the table --------------------------------------------------------------------------------
COLUMNS = [
    ("RMS x (m)", lambda m: m["leader"]["rms_x"], 4),
    ("RMS y (m)", lambda m: m["leader"]["rms_y"], 4),
    ("RMS x, 2nd half (m)", lambda m: m["leader"]["rms_x_second_half"], 4),
    ("RMS y, 2nd half (m)", lambda m: m["leader"]["rms_y_second_half"], 4),
    ("settles < 5 cm (s)", lambda m: m["leader"]["settling_time"], 2),
    ("peak |v| (m/s)", lambda m: m["leader"]["peak_v"], 3),
    ("peak |ω| (rad/s)", lambda m: m["leader"]["peak_omega"], 2),
    ("energy ∫v²+ω² dt", lambda m: m["leader"]["control_energy"], 2),
    ("followers: max final |v_i − v_0| (m/s)", lambda m: m["consensus"]["max_abs_final_speed_error"], 4),
    ("followers: max final |φ_i − φ_0 − lag| (rad)", lambda m: _lag_residual(m), 4),
    ("followers: speeds settle < 0.01 (s)", lambda m: m["consensus"]["speed_settling_time"], 2),
    ("formation: worst RMS, 2nd half (m)", lambda m: _worst(m.get("formation"), "rms_error_second_half"), 4),
    ("closest pair (m)", lambda m: m.get("safety", {}).get("min_distance", NOT_MEASURED), 3),
    ("closest bodies (m)", lambda m: m.get("safety", {}).get("min_gap", NOT_MEASURED), 3),  # robots of different sizes
    ("collisions", lambda m: m.get("safety", {}).get("collisions", NOT_MEASURED), 0),
]

#: A column a run does not have (no formation, no contact count): shown as a dash.
NOT_MEASURED = "—"


def _worst(section: dict | None, key: str):
    """The largest ``key`` over a section's entries (NOT_MEASURED without the section)."""
    return max(entry[key] for entry in section.values()) if section else NOT_MEASURED


def _lag_residual(metrics: dict) -> float | None:
    """Worst final heading error against the lag the graph predicts (the steady state on a circle)."""
    followers = metrics["followers"].values()
    if not followers or any("predicted_heading_lag" not in f for f in followers):
        return None
    return float(max(abs(f["final_heading_error"] - f["predicted_heading_lag"]) for f in followers))


def _cell(value, digits: int) -> str:
    if isinstance(value, str):
        return value
    if value is None:
        return "never"
    if value != 0 and abs(value) < 0.5 * 10.0**-digits:  # would print as 0.0000: show its size
        return f"{value:.1e}"
    return f"{value:.{digits}f}"


def table_rows(results: dict) -> list[list[str]]:
    rows = []
    for name, result in results.items():
        if "metrics" not in result:
            rows.append([name, f"run failed: {result.get('error', '?')}"] + [""] * (len(COLUMNS) - 1))
            continue
        rows.append([name] + [_cell(get(result["metrics"]), digits) for _, get, digits in COLUMNS])
    rows.append(
        ["paper (Section 6)", f"{PAPER_RMS['rms_x']:.4f}", f"{PAPER_RMS['rms_y']:.4f}"] + ["—"] * (len(COLUMNS) - 2)
    )
    return rows


def markdown_table(results: dict) -> str:
    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    header = ["controller"] + [c[0] for c in COLUMNS]
    lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in table_rows(results)]
    return "\n".join(lines)


def text_table(results: dict) -> str:
    header = ["controller"] + [c[0] for c in COLUMNS]
    rows = table_rows(results)
    widths = [max(len(r[k]) for r in [header] + rows) for k in range(len(header))]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(lines)


# -- the front ---------------------------------------------------------------------------------
#: (peak |v|, peak |omega|) budgets of the equal-effort table
BUDGETS = ((0.22, 2.84), (1.0, 5.0), (3.0, 15.0), (10.0, 30.0), (math.inf, math.inf))


def _pose_slug(pose: tuple[float, float, float]) -> str:
    """An ``X,Y,PHI`` start's pose as a file-name part, one pose to one name
    (``1.5,-2,0`` -> ``1p5_m2p0_0p0``; ``repr`` of a float is exact)."""
    return "_".join(repr(float(v)).replace(".", "p").replace("-", "m").replace("+", "") for v in pose)


def _front_cell(p) -> str:
    if p is None:
        return "| – | – | – | – | – | – |"
    e = p.evaluation
    return f"| {p.design.name} | {e.rms:.4f} | {e.rms_second_half:.1e} | {e.peak_v:.3f} | {e.peak_omega:.3f} | {e.energy:.2f} |"


def _output_folder(out: str | None, kind: str, scenario_name: str) -> Path:
    """``--out``, or ``runs/<kind>-<scenario>-<date>``, made new (a usage error if it cannot be)."""
    try:
        return new_output_folder(out, f"{kind}-{scenario_name}-{time.strftime('%Y%m%d-%H%M%S')}")
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None


def front_command(args, scenario) -> int:
    starts = args.start or ["scenario"]
    poses = {name: start_pose(name, scenario) for name in starts}
    out = _output_folder(args.out, "front", scenario.name)
    designs = default_designs(scenario.leader.kanayama or None)
    duration = args.duration or scenario.duration
    md = [
        f"# RMS-effort front: {scenario.name}, {duration:g} s, leader alone (offline)",
        "",
        f"{len(designs)} designs: "
        + ", ".join(f"{f} {sum(d.family == f for d in designs)}" for f in dict.fromkeys(d.family for d in designs))
        + ". Non-dominated: no other design has an RMS and a peak |v|, peak |ω| and energy all at most its own.",
        "",
    ]
    summary: dict[str, Any] = {"scenario": str(scenario.path), "duration": duration, "fronts": {}}
    for start, pose in poses.items():
        for limits_name, limits in (("unlimited", ActuatorLimits()), ("burger", BURGER)):
            mission = Mission.from_scenario(scenario, pose0=pose, limits=limits, name=f"{scenario.name} {start}")
            mission = replace(mission, duration=duration)
            started = time.monotonic()
            points = run_front(mission, designs, progress=lambda line: print(line, file=sys.stderr))
            wall = time.monotonic() - started
            key = f"{start}_{limits_name}"
            slug = key if start in NAMED_STARTS else _pose_slug(pose) + f"_{limits_name}"
            figure = front_figure(
                points,
                f"{scenario.name}, start {start} {tuple(round(v, 3) for v in pose)}, "
                f"{'no actuator limits' if limits_name == 'unlimited' else 'TurtleBot3 Burger limits'}",
                out / f"front_{slug}.png",
            )
            words = describe(points)
            summary["fronts"][key] = {
                "start": start,
                "pose": list(pose),
                "limits": limits_name,
                "wall_s": wall,
                "figure": figure.name,
                "summary": words,
                "points": [p.to_dict() for p in points],
            }
            md += [f"## start {start} {tuple(round(v, 3) for v in pose)}, {limits_name}", ""]
            md += [f"- {w}" for w in words] + [""]
            md += [
                "| budget peak \\|v\\|, \\|ω\\| | family | best design within | RMS (m) | RMS 2nd half | peak \\|v\\| | peak \\|ω\\| | energy |",
                "|---|---|---|---|---|---|---|---|",
            ]
            budgets = BUDGETS if limits_name == "unlimited" else ((math.inf, math.inf),)
            for budget, family, best in equal_budget_table(points, budgets):
                label = "none" if not math.isfinite(budget[0]) else f"{budget[0]:g}, {budget[1]:g}"
                md.append(f"| {label} | {family} " + _front_cell(best))
            md += ["", f"![front]({figure.name})", ""]
            print(f"front: {key}: {len(points)} designs in {wall:.0f} s; {words[-1]}")
    write_json_atomic(out / "front.json", summary)
    write_text_atomic(out / "front.md", "\n".join(md))
    print(f"front: {out / 'front.md'}, {out / 'front.json'}")
    return EXIT_OK


def command(argv: list[str]) -> int:
    """``cmas compare`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""

    args = parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        scenario.check_duration(args.duration)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    if args.front:
        return front_command(args, scenario)
    # held (until this process ends) for every run of the comparison, which use it under this lease;
    # taken before the output folder is made: a refusal leaves nothing
    lease = domains.lease_for_args(args, f"cmas compare {scenario.name}", args.out or str(Path.cwd() / "runs"))
    out = _output_folder(args.out, "compare", scenario.name)
    if lease is not None:
        lease.note(f"cmas compare {scenario.name}", str(out))
        os.environ[domains.INHERITED] = str(lease.domain_id)
    duration = args.duration or scenario.duration
    print(
        f"compare: {scenario.name}, {duration:g} s simulated, controllers {', '.join(args.controllers)}; "
        f"output {out}; ROS domain {args.domain_id}"
    )
    results: dict[str, dict] = {}
    for name in args.controllers:
        results[name] = run_controller(name, args, scenario.path, out)
    overlay = write_overlay(results, out, scenario.name)
    write_comparison(results, out, scenario, duration, overlay)
    print(text_table(results))
    print(
        f"compare: table in {out / 'compare.md'} and {out / 'compare.json'}"
        + (f", overlay {overlay}" if overlay else "")
    )
    return EXIT_OK if all("metrics" in r for r in results.values()) else EXIT_RUN_FAILED


def run_controller(name: str, args, scenario_path: Path, out: Path) -> dict[str, Any]:
    """Run controller ``name`` as a whole ``cmas run`` under ``out/runs/<name>``: its entry of
    ``compare.json`` (its command, its figures from ``metrics.json`` or its error)."""
    run_out = out / "runs" / name
    cmd = run_command(name, scenario_path, args.duration, run_out, args.domain_id)
    started = time.monotonic()
    code, message = run_one(name, cmd, args.timeout)
    entry: dict[str, Any] = {
        "command": _display(cmd),
        "description": CONTROLLERS[name][1],
        "wall_s": time.monotonic() - started,
        "bag": str(run_out / "bag"),
    }
    metrics_file = run_out / "bag" / "metrics.json"
    if code == 0 and metrics_file.is_file():
        entry["metrics"] = json.loads(metrics_file.read_text())
        lead = entry["metrics"]["leader"]
        print(
            f"compare: {name}: RMS x {lead['rms_x']:.4f} m, y {lead['rms_y']:.4f} m "
            f"(second half {lead['rms_x_second_half']:.4f}, {lead['rms_y_second_half']:.4f}) in {entry['wall_s']:.0f} s"
        )
        if args.report:
            make_report(run_out / "bag")
    else:
        entry["error"] = message or f"cmas run exited with code {code}"
        print(f"compare: {name}: run failed: {entry['error']}", file=sys.stderr)
    return entry


def write_comparison(results: dict, out: Path, scenario, duration: float, overlay: Path | None) -> None:
    """``compare.json`` (every run's entry) and ``compare.md`` (the table, the commands, the overlay)."""
    summary = {
        "scenario": str(scenario.path),
        "scenario_name": scenario.name,
        "duration": duration,
        "paper": PAPER_RMS,
        "columns": [c[0] for c in COLUMNS],
        "controllers": list(results),
        "runs": results,
        "overlay": overlay.name if overlay else None,
    }
    write_json_atomic(out / "compare.json", summary)
    md = (
        [
            f"# Controller comparison: {scenario.name}, {duration:g} s",
            "",
            f"Scenario `{_display([str(scenario.path)])}`; every run through the ROS system (`cmas run --speed 0`); "
            "figures from each run's bag.",
            "",
            markdown_table(results),
            "",
            "Commands:",
            "",
            "```sh",
        ]
        + [results[n]["command"] for n in results]
        + ["```", ""]
    )
    if overlay:
        md += [f"![leader paths and errors]({overlay.name})", ""]
    write_text_atomic(out / "compare.md", "\n".join(md))


def main(argv: list[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("compare", command, argv)


if __name__ == "__main__":
    sys.exit(main())
