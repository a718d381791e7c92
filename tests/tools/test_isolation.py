"""Two runs on one machine never mix: a domain in use is refused, a run without one takes a free
one, and a publisher that is not the run's own ends the run as contaminated."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import CMAS, PAPER

pytestmark = [pytest.mark.ros, pytest.mark.processes]


@pytest.fixture
def registry(tmp_path, monkeypatch) -> Path:
    """A domain registry of this test's own (shared by the runs it starts)."""
    folder = tmp_path / "registry"
    monkeypatch.setenv("CMAS_DOMAIN_REGISTRY", str(folder))
    return folder


def start(out: Path, *args: str, env: dict | None = None) -> tuple[subprocess.Popen, Path]:
    """``cmas run`` of the paper scenario in one process (the domain is what these tests are about,
    not the layout: the same nodes and topics, tests/tools/test_layouts.py)."""
    log = out.parent / f"{out.name}.stdout"
    command = [str(CMAS), "run", "--scenario", str(PAPER), "--no-viz", "--progress", "off", "--out", str(out)]
    command += ["--layout", "one-process", *args]
    with open(log, "w") as stdout_file:
        proc = subprocess.Popen(command, stdout=stdout_file, stderr=subprocess.PIPE, text=True, env=env)
    return proc, log


def wait_started(proc: subprocess.Popen, log: Path, timeout: float = 90) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and "run: started" not in log.read_text() and proc.poll() is None:
        time.sleep(0.2)
    assert "run: started" in log.read_text(), log.read_text()


def finish(proc: subprocess.Popen, timeout: float = 180) -> str:
    try:
        return proc.communicate(timeout=timeout)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_a_second_run_on_a_domain_in_use_refuses_and_names_the_first(tmp_path, domain_id, registry):
    # in lockstep (--speed 0): no real-time deadline for a loaded machine to miss; 30 s take well
    # over the second run's start
    first, first_log = start(tmp_path / "first", "--speed", "0", "--duration", "30", "--domain-id", str(domain_id))
    try:
        wait_started(first, first_log)
        second, _ = start(tmp_path / "second", "--speed", "0", "--duration", "2", "--domain-id", str(domain_id))
        stderr = finish(second, 60)
        assert second.returncode == 1, stderr
        assert f"ROS domain {domain_id} is in use by cmas run paper (pid {first.pid}" in stderr, stderr
        assert not (tmp_path / "second").exists(), "a refused run leaves nothing"
    finally:
        stderr = finish(first)
    assert first.returncode == 0, stderr
    assert json.loads((tmp_path / "first" / "bag" / "metrics.json").read_text())["status"] == "complete"


def test_runs_given_no_domain_take_different_free_ones(tmp_path):
    # the machine's registry, as a user's runs share it: a registry of the test's own would take
    # 64 and 65 whatever other runs (another test worker's, a user's) hold on this machine
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "CMAS_DOMAIN_REGISTRY")}
    first, first_log = start(tmp_path / "first", "--speed", "0", "--duration", "40", env=env)
    try:
        wait_started(first, first_log)
        second, second_log = start(tmp_path / "second", "--speed", "0", "--duration", "3", env=env)
        assert finish(second) is not None and second.returncode == 0, second_log.read_text()
    finally:
        finish(first)
    assert first.returncode == 0, first_log.read_text()
    domains = []
    for name in ("first", "second"):
        text = (tmp_path / f"{name}.stdout").read_text()
        domains.append(text.split("ROS_DOMAIN_ID=", 1)[1].split()[0])
        metrics = json.loads((tmp_path / name / "bag" / "metrics.json").read_text())
        assert metrics["status"] == "complete", (name, metrics["status"], metrics.get("health"))
    assert domains[0] != domains[1], domains


#: Once it hears the run's clock, publishes on a topic of the run until that clock has been
#: silent for 2 s (the run is ending: its recorder drains until its topics fall quiet), 20 s at most.
INTRUDER = """
import sys, time, rclpy
from geometry_msgs.msg import Twist
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
rclpy.init()
node = rclpy.create_node("intruder")
ticks = []
node.create_subscription(Clock, "/clock", lambda _: ticks.append(time.monotonic()), qos_profile_sensor_data)
deadline = time.monotonic() + 20
while not ticks and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
pub = node.create_publisher(Twist, "/follower_3/cmd_vel", 10)
print("publishing", flush=True)
while time.monotonic() < deadline and ticks and time.monotonic() - ticks[-1] < 2.0:
    pub.publish(Twist())
    rclpy.spin_once(node, timeout_sec=0.05)
"""


def test_a_foreign_publisher_mid_run_ends_it_as_contaminated(tmp_path, domain_id, registry):
    run, log = start(tmp_path / "run", "--speed", "1", "--duration", "20", "--domain-id", str(domain_id))
    intruder = None
    try:
        wait_started(run, log)
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        intruder = subprocess.Popen([sys.executable, "-c", INTRUDER], env=env, stdout=subprocess.PIPE, text=True)
        stderr = finish(run, 120)
    finally:
        if intruder is not None:
            intruder.send_signal(signal.SIGINT)
            intruder.wait(timeout=30)
    assert run.returncode == 2, stderr
    assert "/follower_3/cmd_vel" in stderr and "intruder" in stderr, stderr
    metrics = json.loads((tmp_path / "run" / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "contaminated", metrics["status"]
