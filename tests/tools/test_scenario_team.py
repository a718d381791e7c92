"""A scenario's team section (cmas_tools.scenario_team): protocol, observer, places and the
safety filter, read and refused by field."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml
from support import SCENARIOS

from cmas_tools.launch.parameters import node_parameters, topics_of
from cmas_tools.scenario import ScenarioError, load_scenario, scenario_from_dict

FORMATION = yaml.safe_load((SCENARIOS / "formation.yaml").read_text())


def test_the_shipped_team_scenarios_load_with_their_team():
    formation = load_scenario("formation")
    assert formation.team.formation and formation.team.observer
    assert formation.team.places["follower_3"] == (0.4854, -0.3527)
    assert formation.team.safety is not None and formation.team.safety.min_distance == 0.3
    crossing = load_scenario("crossing")
    assert crossing.team.safety is not None and crossing.team.safety.obstacles == ((3.0, 1.2, 0.25),)
    paper = load_scenario("paper")
    assert paper.team.protocol == "paper" and not paper.team.observer and paper.team.safety is None


def test_the_team_reaches_the_nodes_parameters(tmp_path):
    scenario = load_scenario("formation")
    params = node_parameters(scenario, tmp_path, None, 10.0)
    follower = params["/follower_3/controller"]["ros__parameters"]
    assert follower["protocol"] == "formation" and follower["place"] == [0.4854, -0.3527]
    assert follower["safety"]["min_distance"] == 0.3 and follower["safety"]["deadlock_breaker"] is True
    assert params["/leader/controller"]["ros__parameters"]["safety"]["deadlock_breaker"] is False
    assert params["/simulator"]["ros__parameters"]["sensing_range"] == 2.0
    assert "/follower_3/surroundings" in topics_of(scenario)
    paper = node_parameters(load_scenario("paper"), tmp_path, None, 10.0)
    assert "safety" not in paper["/follower_3/controller"]["ros__parameters"]
    assert "protocol" not in paper["/follower_3/controller"]["ros__parameters"]
    assert "sensing_range" not in paper["/simulator"]["ros__parameters"]  # the sensor off: its default 0


def edited(edit) -> dict:
    data = copy.deepcopy(FORMATION)
    edit(data)
    return data


REFUSED = {
    "protocol": (lambda d: d.update(protocol="flocking"), "protocol: expected one of"),
    "missing-place": (lambda d: d["followers"][2].pop("place"), "followers[2].place: protocol: formation needs"),
    "place-on-paper": (lambda d: d.update(protocol="paper"), "followers[0].place: a place is for protocol: formation"),
    "place-too-far": (
        lambda d: d["followers"][0].update(place=[-0.6, -3.0]),
        "follower_1: its place (-0.6, -3) m in the leader's frame moves at 0.378 m/s",
    ),
    "place-shape": (lambda d: d["followers"][0].update(place=[1.0]), "followers[0].place: expected shape (2,)"),
    "footprint": (lambda d: d["safety"].update(footprint=0.4), "safety.footprint: expected at most min_distance"),
    "filter-without-distance": (
        lambda d: d["safety"].pop("min_distance"),
        "safety.footprint: a safety filter setting needs safety.min_distance",
    ),
    "obstacle-radius": (
        lambda d: d["safety"].update(obstacles=[[1.0, 1.0, 0.0]]),
        "safety.obstacles[0]: expected [x, y, radius] with radius > 0",
    ),
    "arena": (lambda d: d["safety"].update(arena=[5.0, -5.0, -5.0, 5.0]), "safety.arena: expected [x_min, x_max"),
    "sensing-delay": (
        lambda d: d["safety"].update(sensing_delay=0.03),
        "safety.sensing_delay: expected a whole number of control periods",
    ),
    "observer-gain": (lambda d: d.update(observer={"gain": -1}), "observer.gain: expected a positive number"),
    "filter-without-limits": (
        lambda d: d.update(limits={}),
        "safety.min_distance: the safety filter holds the actuator limits itself: give limits.v_max",
    ),
    "robot-footprint": (
        lambda d: d["followers"][0].update(footprint=-1),
        "followers[0].footprint: expected a positive number",
    ),
    "robot-limits-key": (
        lambda d: d["followers"][0].update(limits={"v": 1}),
        "followers[0].limits.v: unknown key; allowed: omega_max, v_max",
    ),
    "robot-limits-too-slow-for-its-place": (
        lambda d: d["followers"][0].update(limits={"v_max": 0.1}),
        "follower_1: its place (-0.6, 0) m in the leader's frame moves at 0.157 m/s",
    ),
    "leader-limits": (lambda d: d["leader"].update(limits={"v_max": 0.1}), "leader.limits: unknown key"),
    "robot-limits-without-the-team's": (
        lambda d: (d["followers"][0].update(limits={"v_max": 0.3}), d.pop("limits"), d.pop("safety")),
        "followers[0].limits: a robot's own limits need the scenario's limits.v_max and omega_max",
    ),
}


def test_a_team_of_different_robots_reaches_the_simulator_and_every_agent(tmp_path):
    """follower_1 a Waffle (0.306 m, 0.26 m/s, 1.82 rad/s), the others Burgers: its agent and the
    simulator hold its limits, every agent's filter knows every robot's footprint and limits."""
    waffle = {"footprint": 0.306, "limits": {"v_max": 0.26, "omega_max": 1.82}}
    scenario = scenario_from_dict(edited(lambda d: d["followers"][0].update(waffle)), Path("formation.yaml"))
    params = node_parameters(scenario, tmp_path, None, 10.0)
    first = params["/follower_1/controller"]["ros__parameters"]
    other = params["/follower_2/controller"]["ros__parameters"]
    assert (first["v_max"], first["omega_max"], other["v_max"], other["omega_max"]) == (0.26, 1.82, 0.22, 2.84)
    assert first["safety"]["body_radius"] == 0.153 and other["safety"]["body_radius"] == 0.089
    robots = scenario.robot_ids
    assert other["safety"]["robots"] == robots and other["safety"]["reference_footprint"] == 0.178
    assert other["safety"]["robot_footprints"] == [0.306 if r == "follower_1" else 0.178 for r in robots]
    assert other["safety"]["robot_v_max"] == [0.26 if r == "follower_1" else 0.22 for r in robots]
    simulator = params["/simulator"]["ros__parameters"]
    assert simulator["robot_omega_max"] == [1.82 if r == "follower_1" else 2.84 for r in robots]
    assert simulator["robot_footprints"] == other["safety"]["robot_footprints"]
    alike = node_parameters(load_scenario("formation"), tmp_path, None, 10.0)
    assert "robot_v_max" not in alike["/simulator"]["ros__parameters"]
    assert "robots" not in alike["/follower_2/controller"]["ros__parameters"]["safety"]


@pytest.mark.parametrize("case", REFUSED, ids=list(REFUSED))
def test_a_bad_team_section_is_refused_naming_the_field(case):
    edit, words = REFUSED[case]
    with pytest.raises(ScenarioError) as error:
        scenario_from_dict(edited(edit), Path("formation.yaml"))
    assert "formation.yaml: " in str(error.value) and words in str(error.value), str(error.value)


def test_the_team_offline_batch_refuses_a_team_it_does_not_simulate():
    """Its batch runs Section 5 without the filter: a formation or a filtered team is refused,
    never simulated as if it were the paper's (the formation team offline runs those)."""
    from cmas_tools.analysis.team_offline import team_model

    with pytest.raises(ValueError, match="not protocol formation; the formation team offline runs it"):
        team_model(load_scenario("formation"), 1.0)
    data = yaml.safe_load((SCENARIOS / "paper.yaml").read_text()) | {"observer": {"gain": 5.0}}
    with pytest.raises(ValueError, match="not the observer"):
        team_model(scenario_from_dict(data, SCENARIOS / "paper.yaml"), 1.0)
    limited = yaml.safe_load((SCENARIOS / "paper-limited.yaml").read_text())
    limited["followers"][0]["limits"] = {"v_max": 0.26, "omega_max": 1.82}
    with pytest.raises(ValueError, match="limits for every robot, not follower_1's own"):
        team_model(scenario_from_dict(limited, SCENARIOS / "paper-limited.yaml"), 1.0)
    limited["followers"][0] = {k: v for k, v in limited["followers"][0].items() if k != "limits"} | {"footprint": 0.3}
    team_model(scenario_from_dict(limited, SCENARIOS / "paper-limited.yaml"), 1.0)  # a footprint alone: no matter


def test_robots_outside_cmas_without_limits_get_no_default_filter(tmp_path):
    """The filter needs the actuator limits (it holds them itself): a scenario without any gets
    none by default beside robots outside cmas, rather than agents that fail to start."""
    data = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    scenario = scenario_from_dict(data, SCENARIOS / "paper.yaml")
    assert scenario.v_max is None and scenario.team.safety_for(external=True) is None
    params = node_parameters(scenario, tmp_path, None, 10.0, external=True)
    assert "safety" not in params["/follower_1/controller"]["ros__parameters"]


def test_the_formation_team_offline_runs_a_team_of_different_robots():
    """The formation scenario with follower_1 a Waffle, offline for 20 s: each agent holds its own
    limits, no pair's bodies come closer than the clearance min_distance - footprint = 0.122 m,
    and no contact at (f_i + f_j) / 2."""
    import numpy as np

    from cmas_tools.analysis.formation_offline import simulate_formation
    from cmas_tools.analysis.formation_scenario import formation_setup

    waffle = {"footprint": 0.306, "limits": {"v_max": 0.26, "omega_max": 1.82}}
    scenario = scenario_from_dict(edited(lambda d: d["followers"][0].update(waffle)), Path("formation.yaml"))
    setup = formation_setup(scenario, 20.0)
    assert setup.bodies is not None and setup.bodies.footprints[:3] == (0.178, 0.306, 0.178)
    run = simulate_formation(setup)
    assert run.collisions == 0
    footprints = np.array(setup.bodies.footprints)
    i, j = np.triu_indices(len(footprints), 1)
    d = np.hypot(*(run.poses[:, i, :2] - run.poses[:, j, :2]).transpose(2, 0, 1))
    assert (d - (footprints[i] + footprints[j]) / 2).min() >= 0.122 - 1e-6
    speeds = np.abs(run.commands[:, :, 0]).max(axis=0)
    assert speeds[1] <= 0.26 + 1e-12 and max(speeds[2:]) <= 0.22 + 1e-12


def test_a_team_of_different_robots_beside_robots_outside_cmas_is_judged_by_its_bodies():
    """No simulator: the verdict from the recorded states. A Waffle (0.306 m) and a Burger with
    centres 0.34 m apart (above min_distance 0.3 m) have bodies 0.098 m apart, inside the clearance
    0.122 m: not held; a Burger and a smaller robot 0.31 m apart keep 0.171 m: held."""
    import numpy as np

    from cmas_tools.analysis.team_formation import safety_metrics
    from cmas_tools.analysis.team_series import AgentSeries, TeamSeries
    from cmas_tools.scenario_team import SafetySpec

    def series(robot: str, x: float) -> AgentSeries:
        t = np.arange(3) * 0.02
        pose = np.column_stack([np.full(3, x), np.zeros(3), np.zeros(3)])
        return AgentSeries(robot, t, pose, np.zeros((3, 2)), np.zeros((3, 2)), np.ones(3, dtype=bool))

    def judged(xs: dict[str, float], footprints: dict[str, float]) -> dict:
        team = TeamSeries("a", {robot: series(robot, x) for robot, x in xs.items()}, None)  # type: ignore[arg-type]
        return safety_metrics(team, {}, SafetySpec(0.3), footprints, recorded=True)

    mixed = judged({"a": 0.0, "b": 0.34}, {"a": 0.306, "b": 0.178})  # bodies 0.098 m apart: inside 0.122
    assert mixed["min_gap"] == pytest.approx(0.34 - 0.242) and mixed["min_gap_limit"] == pytest.approx(0.122)
    assert mixed["limit_held"] is False and mixed["min_distance"] >= 0.3  # centres alone would say held
    small = judged({"a": 0.0, "b": 0.31}, {"a": 0.178, "b": 0.1})  # bodies 0.171 m apart
    assert small["limit_held"] is True and small["footprint"] == [0.178, 0.1]
    assert "min_gap" not in judged({"a": 0.0, "b": 0.31}, {})  # a team all alike: centres against 0.3 m
