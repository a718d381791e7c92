"""A robot's own impairments: odometry delay and actuator disturbance, in the scenario and on the
ROS path. An odometry delay is the one with a finite delay margin (cmas_follower.delay_margin,
docs/robustness.md): past it the followers' headings oscillate with a growing amplitude."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from support import REPO_ROOT, SCENARIOS, next_domain_id

from cmas_tools.scenario import ScenarioError, scenario_from_dict

PAPER = SCENARIOS / "paper.yaml"
CMAS = REPO_ROOT / "scripts" / "cmas"


def paper_data() -> dict:
    return yaml.safe_load(PAPER.read_text())


def test_defaults_apply_to_every_robot_and_an_entry_wins():
    data = paper_data()
    data["robot_defaults"] = {"odom_delay": 0.1, "disturbance": {"slip": 0.2}}
    data["followers"][2]["odom_delay"] = 0.3
    data["leader"]["disturbance"] = {"v_bias": 0.01}
    scenario = scenario_from_dict(data, PAPER)
    assert [f.impairments.odom_delay for f in scenario.followers] == [0.1, 0.1, 0.3, 0.1, 0.1]
    assert scenario.leader.impairments.odom_delay == 0.1
    assert scenario.leader.impairments.disturbance.v_bias == 0.01
    assert scenario.leader.impairments.disturbance.slip == 0.0, "an entry's disturbance replaces the default"
    assert scenario.followers[0].impairments.disturbance.slip == 0.2


def test_the_parameters_carry_them_to_the_agents_and_the_simulator(tmp_path):
    from cmas_tools.launch.parameters import node_parameters

    data = paper_data()
    data["followers"][1]["odom_delay"] = 0.2
    data["followers"][4]["disturbance"] = {"slip": 0.1}
    scenario = scenario_from_dict(data, PAPER)
    params = node_parameters(scenario, tmp_path, None, scenario.duration)
    assert params["/follower_2/controller"]["ros__parameters"]["odom_delay"] == 0.2
    assert "odom_delay" not in params["/follower_1/controller"]["ros__parameters"], "only where set"
    sim = params["/simulator"]["ros__parameters"]
    assert sim["disturbance.slip"] == [0.0, 0.0, 0.0, 0.0, 0.0, 0.1] and sim["disturbance.v_bias"] == [0.0] * 6
    clean_scenario = scenario_from_dict(paper_data(), PAPER)
    clean = node_parameters(clean_scenario, tmp_path, None, clean_scenario.duration)
    assert not any(k.startswith("disturbance") for k in clean["/simulator"]["ros__parameters"]), "a clean run: none"


@pytest.mark.parametrize(
    "where,value,message",
    [
        ("robot_defaults", {"odom_delay": -0.1}, "robot_defaults.odom_delay: expected a number in 0..3600 s, got -0.1"),
        ("robot_defaults", {"odom_lag": 0.1}, "robot_defaults.odom_lag: unknown key"),
        ("follower", {"disturbance": {"slip": 1.0}}, "followers[0].disturbance.slip: expected a fraction below 1"),
        ("follower", {"disturbance": {"skid": 0.1}}, "followers[0].disturbance.skid: unknown key"),
        ("follower", {"odom_delay": "long"}, "followers[0].odom_delay: expected a number in 0..3600 s, got 'long'"),
    ],
)
def test_bad_robot_impairments_are_clear_errors(where, value, message):
    data = paper_data()
    if where == "robot_defaults":
        data["robot_defaults"] = value
    else:
        data["followers"][0].update(value)
    with pytest.raises(ScenarioError) as caught:
        scenario_from_dict(data, PAPER)
    assert message in str(caught.value) and "paper.yaml" in str(caught.value)


# -- the ROS path ---------------------------------------------------------------------------------
WEIGHT = 10.0  # the paper's graph with every weight x10: the sampled margin of a common delay is 7 steps
SECONDS = 6


def heavy_paper(folder: Path, odom_delay: float) -> Path:
    data = paper_data()
    data["name"] = f"odom-delay-{int(odom_delay * 1000)}ms"
    for f in data["followers"]:
        f["leader_weight"] = f.get("leader_weight", 0.0) * WEIGHT
        f["neighbours"] = {j: w * WEIGHT for j, w in f.get("neighbours", {}).items()}
        f["odom_delay"] = odom_delay
    path = folder / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def follower_turn_rates(out: Path) -> np.ndarray:
    """(followers, steps) commanded omega of each follower, from the bag."""
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.bag.reader import open_bag

    team = read_team(open_bag(out / "bag"))
    n = min(len(a.t) for a in team.agents.values())
    return np.array([a.command[:n, 1] for name, a in team.agents.items() if name != team.leader])


@pytest.mark.ros
@pytest.mark.processes
def test_an_odometry_delay_past_the_margin_makes_the_headings_oscillate_and_one_below_does_not(tmp_path):
    """The margin from cmas_follower.delay_margin: stable at 5 steps of odometry delay, unstable at
    15 (own value 15 steps late, neighbours' 15 or 16). Past the margin the followers' commanded
    turn rates grow from 0.5-1 s to the last 2 s; below it they die out."""
    from cmas_follower.delay_margin import sampled_spectral_radius
    from cmas_tools.scenario import load_scenario

    growth = {}
    for steps in (5, 15):
        scenario = heavy_paper(tmp_path, steps * 0.02)
        graph = load_scenario(scenario).graph()
        radius = sampled_spectral_radius(graph, 0.02, received_steps=steps + 1, own_steps=steps)
        assert (radius < 1) == (steps == 5), f"the theory: spectral radius {radius:.4f} at {steps} steps"
        out = tmp_path / f"run-{steps}"
        result = subprocess.run(
            [str(CMAS), "run", "--scenario", str(scenario), "--duration", str(SECONDS), "--speed", "0"]
            + ["--out", str(out), "--no-viz", "--progress", "off", "--domain-id", str(next_domain_id())]
            + ["--layout", "one-process"],  # the same nodes as processes (test_layouts), less CPU
            capture_output=True,
            text=True,
            timeout=300,
            env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
        )
        assert result.returncode == 0, result.stdout + result.stderr
        check = subprocess.run(
            [str(CMAS), "replay", str(out / "bag"), "--check-controller"], capture_output=True, text=True, timeout=120
        )  # every agent decided on the pose its odom_delay line showed it: reproduced exactly
        assert check.returncode == 0 and "not checked" not in check.stdout, check.stdout + check.stderr
        omega = np.abs(follower_turn_rates(out))
        early, late = omega[:, 25:50].max(), omega[:, -100:].max()  # 0.5-1 s, the last 2 s
        growth[steps] = late / early
    # measured: x0.006 at 5 steps, x12 at 15 (where |omega| h passes pi the unwrapped heading
    # aliases, which bounds the growth: the headings are already spinning)
    assert growth[5] < 0.1, f"below the margin the turn rates die out: x{growth[5]:.3g}"
    assert growth[15] > 3, f"past the margin they grow: x{growth[15]:.3g}"
