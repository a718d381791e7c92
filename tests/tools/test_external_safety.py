"""The safety filter beside robots outside cmas (``cmas run --external-robots``): on by default,
fed by the other robots' states on the network; a follower whose place is the leader's own
position drives head-on at it and never comes closer than ``safety.min_distance``. Fed by the
robots' own range scans (``external.robots.<id>.scan``): robots whose reference runs through a
wall they only scan (the stand-in's ``--wall``) stop short of it."""

from __future__ import annotations

import json

import pytest
import yaml
from standin_run import run_beside_standin
from support import SCENARIOS, cmas

from cmas_tools.bag.reader import open_bag, read_messages
from cmas_tools.launch.parameters import node_parameters
from cmas_tools.scenario import scenario_from_dict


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


WALL = 1.0  # m: the line x = WALL of each robot's odometry frame, which the stand-in scans
FOOTPRINT = 0.178  # m: the external robots' default (a Burger's diameter)


def at_a_wall() -> dict:
    """The leader along +x from (0, 0) at 0.1 m/s, its reference 1.2 m on at the end, through the
    wall x = WALL; one follower beside it, 0.6 m to its right, facing +x too. Both odometry
    frames start on x = 0 facing +x, so the wall each robot's scan shows (x = WALL of its own
    frame) is one wall, x = WALL of the world; each agent's filter gets its robot's scan."""
    data = yaml.safe_load((SCENARIOS / "formation.yaml").read_text())
    data["name"] = "at-a-wall"
    data["duration"] = 12.0
    data["reference"] = {"type": "waypoints", "waypoints": [[0.0, 0.0], [3.0, 0.0]], "speed": 0.1, "closed": False}
    data["leader"]["pose"] = [0.0, 0.0, 0.0]
    data["followers"] = [{"id": "follower_1", "pose": [0.0, -0.6, 0.0], "leader_weight": 1.0, "place": [0.0, -0.6]}]
    del data["safety"]  # the external robots' default filter
    data["external"] = {"robots": {"leader": {"scan": "scan"}, "follower_1": {"scan": "scan"}}}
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
    result, out = run_beside_standin(tmp_path, head_on(), domain_id)
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    safety = metrics["safety"]
    assert safety["source"] == "recorded states" and safety["min_distance_limit"] == 0.3
    assert safety["min_distance"] >= 0.3 - 0.01, safety  # the recorded states: at the decisions
    assert safety["closer_than_footprint_steps"] == 0
    assert safety["filters"]["follower_1"]["changed"] > 0  # the nominal command would have hit the leader
    check = cmas("replay", out / "bag", "--check-controller")  # each filter on the other's recorded states
    assert check.returncode == 0 and "not checked" not in check.stdout, check.stdout + check.stderr


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
def test_robots_driven_at_a_wall_they_only_scan_stop_short_of_it(tmp_path, domain_id):
    report = tmp_path / "standin.json"
    result, out = run_beside_standin(tmp_path, at_a_wall(), domain_id, "--wall", str(WALL), "--report", str(report))
    assert result.returncode == 0, result.stdout + result.stderr
    reached = json.loads(report.read_text())  # each robot's largest x, in its odometry frame
    for robot in ("leader", "follower_1"):
        assert reached[robot]["max_x"] <= WALL - FOOTPRINT / 2 + 0.002, reached  # its body off the wall
    assert reached["leader"]["max_x"] >= WALL - 0.4, reached  # it drove up to the wall (not a robot left standing)
    bag = open_bag(out / "bag")
    x_ref = [m.message.x_ref for m in read_messages(bag, ["/leader/tracking_error"])]
    assert max(x_ref) >= WALL + 0.1  # the leader's reference went through: its nominal command too
    assert max(m.message.x for m in read_messages(bag, ["/leader/state"])) <= WALL - FOOTPRINT / 2 + 0.002
    filters = json.loads((out / "bag" / "metrics.json").read_text())["safety"]["filters"]
    assert filters["leader"]["changed"] > 0, filters  # the filter held the leader back
    check = cmas("replay", out / "bag", "--check-controller")  # a scan is not recorded: named, not checked
    assert check.returncode == 1 and "nothing to check" in check.stderr and "range scan" in check.stderr, check
