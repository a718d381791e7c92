"""``cmas run --external-robots`` of a scenario beside the stand-in robots (standin_robots.py), for
the tests that only read what the run left."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import yaml
from support import CMAS

STANDIN = Path(__file__).with_name("standin_robots.py")


def run_beside_standin(
    tmp_path: Path, data: dict, domain_id: int, *standin_args: str, robots=("leader", "follower_1")
) -> tuple[subprocess.CompletedProcess, Path]:
    """``cmas run --external-robots`` of the scenario ``data`` on ``domain_id`` beside the stand-in
    robots (``robots``, 100 Hz odometry, plus ``standin_args``), the stand-in stopped with SIGINT
    afterwards: the run's result and its output folder."""
    scenario = tmp_path / f"{data['name']}.yaml"
    scenario.write_text(yaml.safe_dump(data))
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with open(tmp_path / "standin.log", "w") as log:
        standin = subprocess.Popen(
            [sys.executable, str(STANDIN), *robots, "--rate", "100", *standin_args],
            stdout=log, stderr=log, env=env,
        )  # fmt: skip
    try:
        out = tmp_path / "run"
        result = subprocess.run(
            [str(CMAS), "run", "--scenario", str(scenario), "--external-robots", "--out", str(out), "--progress",
             "off", "--domain-id", str(domain_id)],
            capture_output=True, text=True, timeout=300, env=env,
        )  # fmt: skip
    finally:
        standin.send_signal(signal.SIGINT)
        standin.wait(timeout=10)
    return result, out
