"""How long a short ``cmas run`` takes, and its stop after the mission, with the run's Fast DDS
profile (0.2 s heartbeats, :mod:`cmas_tools.launch.dds_profile`) against Fast DDS's default 3 s.

Rounds alternate the two, on the paper scenario in lockstep (``--speed 0``) for 1 simulated
second, on loopback and a domain of the benchmark's own. The baseline names a profile file
without any writer profile (``FASTRTPS_DEFAULT_PROFILES_FILE``), which cmas run leaves alone, so
Fast DDS keeps its defaults. The stop is the time from the runner's "run: started" line to the
command's exit: the mission (a fraction of a second in lockstep), every node's end, the bag's
close and the metrics.

    .venv/bin/python benchmarks/bench_run_stop.py --rounds 3 [--domain-id N] [--write]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchdoc import REPO, measured_on, write_section  # noqa: E402

CMAS = REPO / "scripts" / "cmas"
SECTION = "## Stopping a run: the Fast DDS heartbeat"
EMPTY_PROFILE = (
    '<?xml version="1.0" encoding="UTF-8"?>\n<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n'
)


def timed_run(out: Path, domain_id: int, extra_env: dict[str, str]) -> tuple[float, float]:
    """(whole run, stop after "run: started") in seconds of wall time, of one 1 s lockstep run."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_DEFAULT_PROFILES_FILE")}
    env |= {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **extra_env}
    command = [str(CMAS), "run", "--scenario", "paper", "--duration", "1", "--speed", "0", "--no-viz"]
    command += ["--progress", "off", "--domain-id", str(domain_id), "--out", str(out)]
    started = begin = time.monotonic()
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("run: started"):
            started = time.monotonic()
    end = time.monotonic()
    if proc.wait() != 0 or not any(line.startswith("run: status: complete") for line in lines):
        raise SystemExit("bench_run_stop: a run did not complete:\n" + "".join(lines[-20:]))
    return end - begin, end - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="runs of each kind (default 3)")
    parser.add_argument("--domain-id", type=int, default=88, help="the runs' ROS domain (default 88)")
    parser.add_argument("--write", action="store_true", help=f"write the {SECTION!r} section of docs/benchmarks.md")
    args = parser.parse_args()
    load_before = os.getloadavg()[0]
    results: dict[str, list[tuple[float, float]]] = {"profile": [], "default": []}
    with tempfile.TemporaryDirectory() as tmp:
        empty = Path(tmp) / "no-writer-profile.xml"
        empty.write_text(EMPTY_PROFILE)
        for k in range(args.rounds):
            for kind, env in (("default", {"FASTRTPS_DEFAULT_PROFILES_FILE": str(empty)}), ("profile", {})):
                whole, stop = timed_run(Path(tmp) / f"{kind}-{k}", args.domain_id, env)
                results[kind].append((whole, stop))
                print(
                    f"{kind:8s} round {k + 1}: run {whole:5.2f} s, from the start to the exit {stop:5.2f} s", flush=True
                )
    median = {kind: tuple(statistics.median(r[i] for r in runs) for i in (0, 1)) for kind, runs in results.items()}
    (d_whole, d_stop), (p_whole, p_stop) = median["default"], median["profile"]
    text = f"""{SECTION}

{measured_on()} (load average {load_before:.1f} at the start), with
`.venv/bin/python benchmarks/bench_run_stop.py --rounds {args.rounds}`: a 1 s lockstep run of the paper
scenario as processes, {args.rounds} rounds of each kind alternated, medians.

| Fast DDS writers' heartbeat | whole `cmas run` | from "run: started" to the exit |
|---|---|---|
| default, 3 s (baseline) | {d_whole:.2f} s | {d_stop:.2f} s |
| cmas run's profile, 0.2 s | {p_whole:.2f} s | {p_stop:.2f} s |
| ratio | **{d_whole / p_whole:.2f}x** | **{d_stop / p_stop:.2f}x** |

Every node ends by waiting for the acknowledgement of its last messages by every reader (the bag
is complete before the counts are written); a reader acknowledges in answer to a heartbeat, so the
default period made each process's end wait up to 3 s. The test suite runs about a hundred such
runs.
"""
    print(text)
    if args.write:
        write_section(SECTION, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
