"""The safety filter beside robots outside cmas (``cmas run --external-robots``): on by default,
fed by the other robots' states on the network; a follower whose place is the leader's own
position drives head-on at it and never comes closer than ``safety.min_distance``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from support import REPO_ROOT, SCENARIOS

from cmas_tools.launch.parameters import node_parameters
from cmas_tools.scenario import scenario_from_dict

CMAS = REPO_ROOT / "scripts" / "cmas"
STANDIN = Path(__file__).with_name("standin_robots.py")


def head_on() -> dict:
    """The leader along +x from (0, 0); one follower 2.5 m ahead, facing it, whose place is the
    leader's own position: its nominal command drives straight into the leader."""
    data = yaml.safe_load((SCENARIOS / "formation.yaml").read_text())
    data["name"] = "head-on"
    data["duration"] = 10.0
    data["reference"] = {"type": "waypoints", "waypoints": [[0.0, 0.0], [8.0, 0.0]], "speed": 0.1, "closed": False}
    data["leader"]["pose"] = [0.0, 0.0, 0.0]
    data["followers"] = [{"id": "follower_1", "pose": [2.5, 0.0, 3.14159], "leader_weight": 1.0, "place": [0.0, 0.0]}]
    del data["safety"]  # the external robots' default filter
    return data


def test_robots_outside_cmas_get_the_filter_on_their_neighbours_states_unless_turned_off(tmp_path):
    scenario = scenario_from_dict(head_on(), tmp_path / "head-on.yaml")
    assert scenario.team.safety is None
    params = node_parameters(scenario, tmp_path, None, 10.0, external=True)
    safety = params["/follower_1/controller"]["ros__parameters"]["safety"]
    assert safety["min_distance"] == 0.3 and safety["state_sources"] == ["leader"]
    assert "safety" not in node_parameters(scenario, tmp_path, None, 10.0)["/follower_1/controller"]["ros__parameters"]
    off = head_on() | {"safety": {"filter": False}}
    params = node_parameters(scenario_from_dict(off, tmp_path / "off.yaml"), tmp_path, None, 10.0, external=True)
    assert "safety" not in params["/follower_1/controller"]["ros__parameters"]
    scanning = head_on() | {"external": {"robots": {"follower_1": {"scan": "scan"}}}}
    params = node_parameters(scenario_from_dict(scanning, tmp_path / "scan.yaml"), tmp_path, None, 10.0, external=True)
    assert params["/follower_1/controller"]["ros__parameters"]["safety"]["scan_topic"] == "/follower_1/scan"


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
def test_a_follower_driven_head_on_at_the_leader_stops_short_of_it(tmp_path, domain_id):
    scenario = tmp_path / "head-on.yaml"
    scenario.write_text(yaml.safe_dump(head_on()))
    env = dict(os.environ)
    with open(tmp_path / "standin.log", "w") as log:
        standin = subprocess.Popen(
            [sys.executable, str(STANDIN), "leader", "follower_1", "--rate", "100"], stdout=log, stderr=log, env=env
        )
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
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    safety = metrics["safety"]
    assert safety["source"] == "recorded states" and safety["min_distance_limit"] == 0.3
    assert safety["min_distance"] >= 0.3 - 0.01, safety  # the recorded states: at the decisions
    assert safety["closer_than_footprint_steps"] == 0
    assert safety["filters"]["follower_1"]["changed"] > 0  # the nominal command would have hit the leader
