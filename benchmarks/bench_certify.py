"""Benchmark (not a test): how long ``cmas certify`` takes, and what it answers, on the paper's mission.

A copy of the shipped bounded design (``gains/bounded.json``) and of ``paper-limited.yaml`` (the
Burger's limits, 50 Hz) in a temporary folder, so the certificate is proved from nothing: the
first run proves the invariant level sets and the reach from the paper's start; the next ones
reuse the level sets (re-checked) and prove their own reach. Then ``cmas synth --verify``
re-checks everything. Wall times of the whole command (process start and imports included).

    .venv/bin/python benchmarks/bench_certify.py [--boxes] [--write docs/benchmarks.md]

``--boxes`` adds start boxes around the paper's start (+-1, 2, 3 mm and rad/1000, and the issue's
+-5 cm, 0.05 rad).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from benchdoc import REPO as ROOT
from benchdoc import measured_on, write_section

SECTION = "## cmas certify: the leader's run proved"
RUNS = [
    ("paper start, certificate proved from nothing", ["--start", "scenario"]),
    ("paper start, level sets reused", ["--start", "scenario"]),
    ("heading-off", ["--start", "heading-off"]),
    ("behind", ["--start", "behind"]),
]
BOXES = [
    ("paper start +- 1 mm, 0.001 rad", ["--start", "scenario", "--box", "0.001,0.001,0.001"]),
    ("paper start +- 2 mm, 0.002 rad", ["--start", "scenario", "--box", "0.002,0.002,0.002"]),
    ("paper start +- 3 mm, 0.003 rad", ["--start", "scenario", "--box", "0.003,0.003,0.003"]),
    ("paper start +- 5 cm, 0.05 rad", ["--start", "scenario", "--box", "0.05,0.05,0.05"]),
]


def _cmas(*args: str) -> tuple[float, int, str]:
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "cmas_tools.cli", *args], capture_output=True, text=True)
    return time.perf_counter() - started, done.returncode, done.stdout + done.stderr


def _answer(out: str) -> str:
    entry = re.findall(r"reach into (S_\S+): (?:every trajectory from the box by ([\d.]+) s|not proved)", out)
    parts = [f"{name} {t} s" if t else f"{name} not proved" for name, t in entry]
    settling = re.search(r"from ([\d.]+) s on \(certified\)", out)
    if settling:
        parts.append(f"settled to 5 cm from {settling.group(1)} s")
    why = re.search(
        r"why: .*?(the box holds starts that turn different ways|the simulation from .*? within the horizon|every sampled start enters in simulation)",
        out,
    )
    if why:
        parts.append(why.group(1))
    return "; ".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--boxes", action="store_true")
    parser.add_argument("--write", help="docs/benchmarks.md to write the section into")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as folder_name:
        folder = Path(folder_name)
        shutil.copy(ROOT / "ros2_ws/src/cmas_leader/gains/bounded.json", folder / "bounded.json")
        data = yaml.safe_load((ROOT / "ros2_ws/src/cmas_tools/scenarios/paper-limited.yaml").read_text())
        data["leader"]["gains"] = "bounded.json"
        (folder / "burger.yaml").write_text(yaml.safe_dump(data))
        for label, extra in RUNS + (BOXES if args.boxes else []):
            seconds, code, out = _cmas("certify", "--scenario", str(folder / "burger.yaml"), *extra)
            verdict = "covered" if code == 0 else "NOT covered" if code == 2 else f"exit {code}"
            rows.append(f"| {label} | {verdict} | {_answer(out)} | {seconds:.1f} |")
            print(rows[-1], flush=True)
        seconds, code, out = _cmas("synth", "--verify", str(folder / "bounded.json"))
        rows.append(
            f"| `cmas synth --verify` of the gains and this certificate | exit {code} | every check re-run | {seconds:.1f} |"
        )
    lines = [
        SECTION,
        "",
        f"`.venv/bin/python benchmarks/bench_certify.py{' --boxes' if args.boxes else ''}` ({measured_on()}): "
        "the shipped bounded design on `paper-limited.yaml` (Burger limits, 50 Hz, the paper's circle), "
        "each row one `cmas certify --scenario ... --start ...` process, wall time.",
        "",
        "| run | answer | entry into the invariant sets, settling, or why not | wall time (s) |",
        "|---|---|---|---|",
        *rows,
    ]
    print("\n".join(lines))
    if args.write:
        write_section(SECTION, "\n".join(lines) + "\n", Path(args.write))


if __name__ == "__main__":
    main()
