"""A short whole mission (simulator, leader, five followers) in one process, one executor."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml
from support import GAINS, SCENARIOS, spin_until

pytestmark = pytest.mark.ros

PAPER = SCENARIOS / "paper.yaml"


def paper_scenario(**leader_overrides):
    from cmas_tools.scenario import scenario_from_dict

    data = yaml.safe_load(PAPER.read_text())
    data = copy.deepcopy(data)
    data["leader"].update(leader_overrides)
    return scenario_from_dict(data, PAPER)


def run_inprocess(executor, ros_context, scenario, duration, tmp_path):
    """Run the team to ``duration`` s; return (leader states, tracking errors, follower states)."""
    from inprocess_team import build_team
    from rclpy.node import Node

    from cmas_msgs.msg import AgentState, TrackingError

    simulator, leader, followers = build_team(scenario, ros_context, tmp_path, duration=duration, speed=0.0)
    probe = Node("probe", context=ros_context)
    states = {rid: [] for rid in scenario.robot_ids}
    errors = []
    for rid in scenario.robot_ids:
        probe.create_subscription(AgentState, f"/{rid}/state", states[rid].append, 100)
    probe.create_subscription(TrackingError, f"/{scenario.leader.id}/tracking_error", errors.append, 100)
    for node in (simulator, leader, *followers, probe):
        executor.add_node(node)
    # discovery inside one process is quick but not instant: wait until every odom has its agent
    assert spin_until(executor, lambda: all(p.publisher.get_subscription_count() >= 1 for p in simulator.odom_pubs), 20)
    assert spin_until(
        executor,
        lambda: all(
            probe.count_publishers(f"/{f.id}/state") >= 1
            and followers[0].count_subscribers(f"/{scenario.leader.id}/state") >= 2
            for f in scenario.followers
        ),
        20,
    )
    simulator.start()
    assert spin_until(executor, lambda: simulator.done, timeout=240), f"simulation stuck at t={simulator.sim_time}"
    spin_until(executor, lambda: False, timeout=0.3)  # let the last replies arrive
    return states, errors, simulator


@pytest.mark.parametrize("controller", ["kanayama", "convex"])
def test_short_mission_converges(executor, ros_context, tmp_path, controller):
    overrides = {"controller": controller}
    if controller == "convex":
        gains = GAINS / "repaired.json"
        if not gains.exists():
            pytest.fail(f"{gains} is missing: the shipped repaired gains are part of the repository")
    scenario = paper_scenario(**overrides)
    states, errors, simulator = run_inprocess(executor, ros_context, scenario, 6.0, tmp_path)
    n_steps = int(round(6.0 * scenario.control_rate))
    assert simulator.commands_missing == [0] * len(scenario.robot_ids), "every robot answered every control step"
    assert simulator.extra_commands == [0] * len(scenario.robot_ids), "and only once"

    norms = np.array([math.hypot(e.e_x, e.e_y) for e in errors])
    assert len(errors) >= n_steps
    assert norms[0] > 1.0, "the leader starts 2 m from the reference"
    assert norms[-1] < 0.25 * norms[0], f"leader error did not shrink: {norms[0]:.3f} -> {norms[-1]:.3f} m"

    leader_speed = states[scenario.leader.id][-1].consensus_speed
    for f in scenario.followers:
        received = [s for s in states[f.id] if s.healthy]
        assert received, f"{f.id} never drove"
        start_gap = abs(received[0].consensus_speed - states[scenario.leader.id][0].consensus_speed)
        end_gap = abs(received[-1].consensus_speed - leader_speed)
        assert end_gap < max(0.5 * start_gap, 0.05), f"{f.id}: speed gap {start_gap:.3f} -> {end_gap:.3f} m/s"


@pytest.mark.parametrize("scenario_file", ["paper.yaml", "paper-limited.yaml"])
def test_ros_team_matches_the_offline_simulator(executor, ros_context, tmp_path, scenario_file):
    """The distributed system adds no error of its own: leader RMS within 5 % of the offline run
    (same controller, gains, reference, rates and limits)."""
    from cmas_tools.analysis.metrics import tracking_summary
    from cmas_tools.commands.offline import offline_leader_run, offline_summary
    from cmas_tools.scenario import load_scenario

    scenario = load_scenario(SCENARIOS / scenario_file)
    duration = 8.0
    states, errors, _ = run_inprocess(executor, ros_context, scenario, duration, tmp_path)
    leader_states = {
        round(s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec, 6): s for s in states[scenario.leader.id]
    }
    t = np.array([e.header.stamp.sec + 1e-9 * e.header.stamp.nanosec for e in errors])
    pose = np.array([[leader_states[round(tk, 6)].x, leader_states[round(tk, 6)].y] for tk in t])
    ref = np.array([[e.x_ref, e.y_ref] for e in errors])
    cmd = np.array([[e.v_cmd, e.omega_cmd] for e in errors])
    ros = tracking_summary(t, pose, ref, cmd)
    offline = offline_summary(offline_leader_run(scenario, duration))
    for key in ("rms_x", "rms_y"):
        assert ros[key] == pytest.approx(offline[key], rel=0.05), (
            f"{key}: ROS {ros[key]:.5f} vs offline {offline[key]:.5f}"
        )
    assert len(t) == int(round(duration * scenario.control_rate)) + 1
