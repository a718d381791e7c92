"""Lockstep means lockstep, and a run that is not nominal says so (status, counts, exit code).

In lockstep the simulator integrates nothing until each robot answered the control step; an
agent whose odometry pauses must not answer for it (its watchdog only logs), the simulator takes
one answer per robot and step, and counts the steps it had to continue without one. At ``--speed
K`` it counts the control steps published late and the real-time factor reached. ``cmas run``
classifies the run (cmas_tools.analysis.run_status) and exits by its status.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from support import REPO_ROOT, SCENARIOS, cmas_run, leader_samples, spin_until

PAPER = SCENARIOS / "paper.yaml"
CMAS = REPO_ROOT / "scripts" / "cmas"
CIRCLE = {"type": "circle", "center": [0.0, 0.0], "radius": 2.0, "speed": 0.2, "direction": 1, "start_phase": 0.0}


def metrics_of(out: Path) -> dict:
    return json.loads((out / "bag" / "metrics.json").read_text())


def summary_of(stdout: str) -> list[str]:
    """The summary: the lines after the run started."""
    lines = stdout.splitlines()
    return lines[next(i for i, line in enumerate(lines) if line.startswith("run: started")) + 1 :]


# -- the agent and the simulator, in one process ---------------------------------------------
def odometry(t: float, x: float, y: float, yaw: float):
    from nav_msgs.msg import Odometry

    from cmas_common.conversions import set_quaternion_from_yaw, time_msg

    msg = Odometry()
    msg.header.stamp = time_msg(t)
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    set_quaternion_from_yaw(msg.pose.pose.orientation, yaw)
    return msg


def twist(v: float, omega: float = 0.0):
    from geometry_msgs.msg import Twist

    msg = Twist()
    msg.linear.x, msg.angular.z = v, omega
    return msg


@pytest.mark.ros
@pytest.mark.parametrize("lockstep_source", [True, False], ids=["lockstep source", "free-running source"])
def test_a_lockstep_agent_only_logs_a_stall(executor, ros_context, lockstep_source):
    """Odometry that stops: from a lockstep simulator the agent sends nothing (the simulator waits
    for its answer); from any other source it sends a zero command, as before."""
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    from cmas_leader.leader_node import LeaderNode
    from cmas_msgs.msg import AgentState
    from cmas_tools.launch.parameters import as_parameter_overrides

    values = {"controller": "kanayama", "reference": CIRCLE, "odom_timeout": 0.3, "lockstep_source": lockstep_source}
    leader = LeaderNode(context=ros_context, namespace="/leader", parameter_overrides=as_parameter_overrides(values))
    probe = Node("probe", context=ros_context)
    odom = probe.create_publisher(Odometry, "/leader/odom", 10)
    cmds, states = [], []
    probe.create_subscription(Twist, "/leader/cmd_vel", cmds.append, 100)
    probe.create_subscription(AgentState, "/leader/state", states.append, 100)
    for node in (leader, probe):
        executor.add_node(node)
    assert spin_until(executor, lambda: odom.get_subscription_count() > 0 and probe.count_publishers("/leader/state"))
    assert spin_until(executor, lambda: leader.cmd_pub.publisher.get_subscription_count() > 0)
    odom.publish(odometry(1.5, 2.0, 2.0, math.pi / 2))
    assert spin_until(executor, lambda: len(states) >= 1), "the agent did not answer"
    assert spin_until(executor, lambda: leader.stalled, timeout=5), "the watchdog never noticed the stall"
    spin_until(executor, lambda: False, timeout=0.3)  # anything it sent has arrived
    if lockstep_source:
        assert (len(cmds), len(states)) == (1, 1), "no zero command, no state a neighbour would take"
        assert leader.odom_stall_stamps == [1.5] and leader.watchdog_stop_stamps == []
    else:
        assert len(cmds) == 2 and cmds[-1].linear.x == 0.0 and states[-1].status == "stale odom"
        assert leader.watchdog_stop_stamps == [1.5] and leader.odom_stall_stamps == []
    odom.publish(odometry(1.52, 2.0, 2.0, math.pi / 2))
    assert spin_until(executor, lambda: not leader.stalled), "fresh odometry ends the stall"


def simulator(context, **params):
    from cmas_sim.sim_node import SimulatorNode
    from cmas_tools.launch.parameters import as_parameter_overrides

    values = {"robots": ["r1", "r2"], "initial_poses": [0.0] * 6, "duration": 0.1, "speed": 0.0, **params}
    return SimulatorNode(context=context, parameter_overrides=as_parameter_overrides(values))


@pytest.mark.ros
def test_the_simulator_takes_one_answer_per_robot_and_step(ros_context):
    """A second command before the step's end (a watchdog's zero) answers nothing: ignored and
    counted. The commands are handed to the subscription callback directly, in a known order."""
    sim = simulator(ros_context, command_wait=60.0)
    sim.start()
    while not sim.done:
        step = sim.step
        sim._on_cmd(0, twist(1.0))  # r1's answer
        sim._on_cmd(0, twist(0.0))  # then a zero command for the same step, while r2 is awaited
        assert sim.step == step, "the step waits for r2"
        sim._on_cmd(1, twist(1.0))  # r2's answer: the step goes on
    assert sim.extra_commands == [5, 0] and sim.commands_missing == [0, 0]
    assert sim.poses[0, 0] == sim.poses[1, 0] == pytest.approx(0.1), "r1 drove on its answers only"


@pytest.mark.ros
def test_the_simulator_counts_the_steps_it_continued_without_a_command(executor, ros_context):
    sim = simulator(ros_context, command_wait=0.01)
    executor.add_node(sim)
    sim.start()
    assert spin_until(executor, lambda: sim.done, timeout=30)
    assert sim.commands_missing == [5, 5], "each of the 5 awaited control steps, for each robot"
    assert sim.late_steps == 0, "no pacing at --speed 0: no deadline to miss"


@pytest.mark.ros
def test_the_simulator_counts_late_steps_and_the_real_time_factor(executor, ros_context):
    """At 1000x real time one control period is 20 us of wall time: no Python loop publishes every
    step within it, so steps are late and the factor reached is below the one asked."""
    sim = simulator(ros_context, speed=1000.0, lockstep=False, duration=2.0)
    executor.add_node(sim)
    sim.start()
    assert spin_until(executor, lambda: sim.done, timeout=30)
    assert sim.control_steps == 101 and sim.late_steps > 0
    assert 0 < sim.real_time_factor() < 1000.0


# -- cmas run ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def clean_run(paper_lockstep_run) -> tuple[Path, subprocess.CompletedProcess]:
    """The session's 5 s lockstep run (--speed 0) of the paper scenario (tests/conftest.py)."""
    return paper_lockstep_run


@pytest.mark.ros
@pytest.mark.processes
def test_a_clean_lockstep_run_is_complete_and_tracks_as_offline(clean_run):
    from cmas_tools.commands.offline import offline_leader_run
    from cmas_tools.scenario import load_scenario

    out, result = clean_run
    assert result.returncode == 0, result.stdout + result.stderr
    assert summary_of(result.stdout)[0] == "run: status: complete", "the status comes first"
    metrics = metrics_of(out)
    assert metrics["status"] == "complete" and metrics["health"]["reasons"] == []
    t, pose, command = leader_samples(out)
    offline = offline_leader_run(load_scenario(PAPER), duration=5.0)
    assert len(t) == len(offline.t) == 251
    # Bit for bit: the offline simulator reads time and heading through the messages' arithmetic
    # (cmas_common.wire); without that, the stamps' nanoseconds and the quaternion leave 7e-15 m.
    assert np.array_equal(t, offline.t), f"t differs by up to {np.max(np.abs(t - offline.t)):.3g} s"
    assert np.array_equal(pose, offline.pose), f"pose differs by up to {np.max(np.abs(pose - offline.pose)):.3g}"
    assert np.array_equal(command, offline.command), (
        f"command differs by up to {np.max(np.abs(command - offline.command)):.3g}"
    )


@pytest.mark.ros
@pytest.mark.processes
def test_a_follower_stopped_for_2_s_never_passes_for_a_clean_run(clean_run, tmp_path, domain_id):
    """SIGSTOP follower_1 for 2 s mid-run: either the clean run's leader, bit for bit, and
    complete; or degraded, exit 2, the counts naming follower_1. Never exit 0 with another result
    (as before issue 11: every agent's watchdog zero became a step's command, exit 0, lost none)."""
    clean_out, clean = clean_run
    assert clean.returncode == 0, clean.stdout + clean.stderr
    out, log = tmp_path / "run", tmp_path / "stdout.txt"
    args = ["--scenario", PAPER, "--duration", 5, "--speed", 0, "--domain-id", domain_id]
    with open(log, "w") as stdout:
        proc = subprocess.Popen(
            [str(CMAS), "run", "--out", str(out), "--progress", "off", "--no-viz", *map(str, args)],
            stdout=stdout,
            stderr=subprocess.PIPE,
            text=True,
        )
    follower = None
    try:
        deadline = time.monotonic() + 120
        while "run: started" not in log.read_text() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        found = subprocess.run(
            ["pgrep", "-f", f"__ns:=/follower_1 --params-file {out / 'params.yaml'}"], capture_output=True, text=True
        )
        assert found.stdout.strip(), f"follower_1 is not running: {log.read_text()}"
        follower = int(found.stdout.split()[0])
        os.kill(follower, signal.SIGSTOP)
        time.sleep(2.0)
        os.kill(follower, signal.SIGCONT)
        follower = None
        _, stderr = proc.communicate(timeout=300)
    finally:
        if follower is not None:
            os.kill(follower, signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
    stdout = log.read_text()
    metrics = metrics_of(out)
    health = metrics["health"]
    assert health["odom_stalls"] or health["commands_missing"], "the stop fell within the mission"
    if proc.returncode == 0:
        assert metrics["status"] == "complete", stdout + stderr
        for mine, clean_one in zip(leader_samples(out), leader_samples(clean_out)):
            assert np.array_equal(mine, clean_one), "a complete run gives the clean run's leader, bit for bit"
    else:
        assert proc.returncode == 2 and metrics["status"] == "degraded", stdout + stderr
        assert "follower_1" in health["commands_missing"], health
        summary = summary_of(stdout)
        assert summary[0] == "run: status: degraded" and any("follower_1" in line for line in summary), summary


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.parametrize(
    "options",
    [(), ("--require-pace",), ("--require-pace", "--allow-degraded")],
    ids=["reported", "required", "required, degraded allowed"],
)
def test_a_run_behind_its_pace_is_right_and_fails_only_a_required_pace(tmp_path, domain_id, options):
    """200x real time is more than any team answers in lockstep (one control period is 0.1 ms of
    wall time). The result is the nominal one, bit for bit the offline leader's: the run is
    complete, exit 0, its pace reported in the summary and metrics.json. Asked to hold the pace
    (--require-pace) it is degraded, exit 2, the summary naming the pace as the reason; with
    --allow-degraded too, exit 0 and a warning. (A team too large for x1, 60 followers, is the
    study benchmarks/bench_required_pace.py.)"""
    from cmas_tools.commands.offline import offline_leader_run
    from cmas_tools.scenario import load_scenario

    out = tmp_path / "run"
    result = cmas_run(
        out, "--scenario", PAPER, "--one-process", "--duration", 2, "--speed", 200, "--domain-id", domain_id, *options
    )
    required, allowed = "--require-pace" in options, "--allow-degraded" in options
    assert result.returncode == (2 if required and not allowed else 0), result.stdout + result.stderr
    metrics = metrics_of(out)
    health = metrics["health"]
    assert health["late_steps"] > 0 and health["real_time_factor"] < 200, health
    assert health["pace_required"] is required, health
    assert metrics["status"] == ("degraded" if required else "complete"), health["reasons"]
    summary = [line.removeprefix("run:").strip() for line in summary_of(result.stdout)]
    assert summary[0] == f"status: {metrics['status']}"
    assert summary[1].startswith("pace: x200 asked, x") and "(not held" in summary[1], summary
    assert summary[1].endswith("(not held, required)" if required else "(not held)"), summary
    assert any(line.startswith("- pace: ") for line in summary) == required, summary
    assert ("accepted by --allow-degraded" in result.stderr) == allowed, result.stderr
    t, pose, command = leader_samples(out)
    offline = offline_leader_run(load_scenario(PAPER), duration=2.0)
    assert np.array_equal(t, offline.t) and np.array_equal(pose, offline.pose)
    assert np.array_equal(command, offline.command), "the pace changes no lockstep result"
