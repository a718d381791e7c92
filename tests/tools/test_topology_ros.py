"""Switching topologies on the real DDS path (issue 12): a scenario's ``graph_schedule:`` section,
its bad inputs, the followers' parameters, and lockstep runs whose followers switch graphs at
simulated time.

The runs are read from their bags: a follower's published speed state and turn rate at every
control step are reproduced bit for bit by :class:`cmas_follower.consensus.FollowerConsensus` from
a state of the source the graph in force names (which of its last few states the follower held
depends on DDS delivery order, so the last three are tried), and by no state of the source it
no longer hears.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from support import REPO_ROOT, SCENARIOS, cmas, cmas_run, cmas_run_in_process, next_domain_id

PAPER = SCENARIOS / "paper.yaml"
CMAS = REPO_ROOT / "scripts" / "cmas"
SECONDS = 10
PERIOD = 0.02  # s: the paper's control period (50 Hz)
#: The runs are in one process: the same nodes and topics as processes (tests/tools/test_layouts.py), less CPU.
ONE_PROCESS = ("--layout", "one-process")

F1, F2, F3, F4, F5 = (f"follower_{k}" for k in range(1, 6))
#: follower_2 hears the leader weakly and starts fast, so its speed stays apart from follower_1's
#: for the whole run: which of the two follower_3 follows is visible in every step.
SLOW_F2 = {F2: {"leader_weight": 0.1}}
FIG4 = {
    F1: {"leader_weight": 1.0},
    F2: {"leader_weight": 1.0},
    F3: {"neighbours": {F1: 1.0}},
    F4: {"neighbours": {F1: 1.0}},
    F5: {"neighbours": {F2: 1.0}},
}
MOVED = dict(FIG4, **SLOW_F2, **{F3: {"neighbours": {F2: 1.0}}})  # follower_3 hears follower_2 instead
A = {F1: {"leader_weight": 1.0}, F2: {}, F3: {"neighbours": {F1: 1.0}}, F4: {}, F5: {"neighbours": {F2: 1.0}}}
B = {F1: {}, F2: {"leader_weight": 1.0}, F3: {}, F4: {"neighbours": {F1: 1.0}}, F5: {"neighbours": {F2: 1.0}}}
JOINT = {"window": 2.0, "graphs": [{"at": float(k), "followers": B if k % 2 else A} for k in range(1, SECONDS)]}


def scenario_data(followers: dict | None = None, schedule: dict | None = None, **top) -> dict:
    """The paper scenario with the followers' graph ``followers`` (their entries' leader_weight and
    neighbours) and ``graph_schedule``, and top-level values ``top``."""
    data = yaml.safe_load(PAPER.read_text())
    data["name"] = "switching"
    for f in data["followers"]:
        if followers is not None:
            f.pop("leader_weight", None)
            f.pop("neighbours", None)
            f.update(copy.deepcopy(followers[f["id"]]))
    if schedule is not None:
        data["graph_schedule"] = copy.deepcopy(schedule)
    data.update(top)
    return data


def scenario_file(folder: Path, data: dict) -> Path:
    path = folder / "switching.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def team_of(out: Path):
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.bag.reader import open_bag

    return read_team(open_bag(out / "bag"))


def reproduced_from(team, follower: str, k: int, source: str, weight: float = 1.0) -> bool:
    """Whether step k of ``follower`` (its speed state after the step, its turn rate) is what the
    core computes from its speed state at step k and one of ``source``'s last three states."""
    from cmas_follower.consensus import FollowerConsensus

    me, heard = team.agents[follower], team.agents[source]
    for lag in range(3):
        stamp = me.t[k] - lag * PERIOD
        j = int(np.argmin(np.abs(heard.t - stamp)))
        if abs(heard.t[j] - stamp) > 1e-6:
            continue
        consensus = FollowerConsensus({source: weight}, initial_speed=float(me.consensus[k, 1]))
        command = consensus.step(float(me.consensus[k, 0]), {source: tuple(heard.consensus[j])}, None, PERIOD)
        if consensus.speed == me.consensus[k + 1, 1] and command.omega == me.command[k, 1]:
            return True
    return False


# -- the section and the parameters --------------------------------------------------------------------
@pytest.mark.ros
def test_each_follower_gets_its_view_of_the_schedule_and_subscribes_to_the_union(tmp_path):
    from cmas_follower.topology import FollowerSchedule
    from cmas_tools.launch.parameters import as_parameter_overrides, expected_graph, node_parameters
    from cmas_tools.scenario import ScenarioError, load_scenario, scenario_from_dict

    network = {"edges": [{"from": F2, "to": F3, "loss": {"model": "bernoulli", "p": 0.3}}]}
    data = scenario_data(schedule={"graphs": [{"at": 4.0, "followers": MOVED}]}, network=network)
    scenario = scenario_from_dict(data, tmp_path / "s.yaml")
    assert scenario.graph_schedule is not None
    assert scenario.graph_schedule.describe() == "graph schedule: 2 graphs (from 0, 4 s), each connected"
    assert scenario.sources_of(F3) == [F1, F2] and (F2, F3) in scenario.graph_edges
    assert scenario.network is not None and scenario.network.channel(F2, F3).loss.p == 0.3, "a scheduled edge"
    params = node_parameters(scenario, tmp_path, None, scenario.duration)
    f3 = params[f"/{F3}/controller"]["ros__parameters"]
    assert f3["neighbours"] == [F1], "the graph from t = 0 stays the follower's own parameters"
    assert f3["graph_schedule"] == {"times": [4.0], "sources": [F1, F2], "weights": [0.0, 1.0]}
    flat = {p.name: p.value for p in as_parameter_overrides(f3)}  # as rclpy holds them
    values = {k.removeprefix("graph_schedule."): v for k, v in flat.items() if k.startswith("graph_schedule.")}
    view = FollowerSchedule.from_parameters(values, {F1: 1.0}, 0.0, "leader")
    assert view == scenario.graph_schedule.follower(F3)
    assert sorted(f3["network"]["from"]) == [F1, F2], "a channel for every source of some graph"
    graph = expected_graph(scenario)
    assert graph[f"/{F2}/state"] == (1, 3), "the recorder, follower_5 and follower_3 (after 4 s) subscribe"
    assert graph[f"/{F1}/state"] == (1, 3)

    # an override of an edge no graph has is refused, listing the union's edges
    bad = scenario_data(
        schedule={"graphs": [{"at": 4.0, "followers": MOVED}]},
        network={"edges": [{"from": F4, "to": F3, "loss": {"model": "bernoulli", "p": 0.3}}]},
    )
    with pytest.raises(ScenarioError, match=r"follower_4 -> follower_3 is not an edge of the graph \(edges: .*"):
        scenario_from_dict(bad, tmp_path / "s.yaml")

    clean = load_scenario(PAPER)
    assert clean.graph_schedule is None
    assert not any(
        "graph_schedule" in v["ros__parameters"]
        for v in node_parameters(clean, tmp_path, None, clean.duration).values()
    )

    shipped = load_scenario("paper-switching")
    assert shipped.graph_schedule is not None and not shipped.graph_schedule.each_connected
    assert "jointly connected over every 8 s window" in shipped.graph_schedule.describe()
    assert shipped.graph_edges == clean.graph_edges, "its graphs take turns over Fig. 4's edges"


# -- bad inputs: one line, exit 1, nothing written ----------------------------------------------------------
BAD = {
    "graph-schedule-times-not-increasing": (
        scenario_data(schedule={"graphs": [{"at": 4.0, "followers": MOVED}, {"at": 3.0, "followers": FIG4}]}),
        [],
        "graph_schedule.graphs[1].at: expected times in increasing order (after graphs[0].at = 4 s), got 3",
    ),
    "graph-schedule-follower-missing": (
        scenario_data(schedule={"graphs": [{"at": 4.0, "followers": {k: MOVED[k] for k in (F1, F2, F3, F5)}}]}),
        [],
        "graph_schedule.graphs[0].followers: missing follower(s) follower_4: every graph lists every follower",
    ),
    "graph-schedule-graph-not-connected": (
        scenario_data(schedule={"graphs": [{"at": 4.0, "followers": B}]}),
        [],
        "graph_schedule.graphs[0]: no path from the leader to follower(s) ['follower_1', 'follower_3', "
        "'follower_4'] (L + M is singular while it is in force): every graph of a schedule must be valid alone, or "
        "give graph_schedule.window (s)",
    ),
    "graph-schedule-window-not-jointly-connected": (
        scenario_data(A, dict(JOINT, window=1.0), duration=float(SECONDS)),
        [],
        "graph_schedule.window: over [0, 1) s the union of the graphs in force (followers (from 0 s)) leaves "
        "follower(s) ['follower_2', 'follower_4', 'follower_5'] without a path from the leader",
    ),
    "graph-schedule-run-beyond-the-mission": (
        scenario_data(A, JOINT, duration=float(SECONDS)),
        ["--duration", 30],
        "--duration: 30 s is longer than the mission of switching.yaml (10 s), and over it graph_schedule.window: "
        "over [9, 11) s",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_graph_schedule_is_refused_in_one_line(tmp_path, case, capsys):
    data, args, words = BAD[case]
    scenario = scenario_file(tmp_path, data)
    before = sorted(p.name for p in tmp_path.iterdir())
    result = cmas_run_in_process(
        capsys, tmp_path / "out", "--scenario", scenario, "--domain-id", next_domain_id(), *args
    )  # refused before any ROS traffic
    assert result.returncode == 1, result.stdout + result.stderr
    (line,) = result.stderr.splitlines()
    where = "" if words.startswith("--") else f"{scenario}: "
    assert line.startswith(f"cmas run: error: {where}{words}"), line
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "nothing written"


# -- runs ------------------------------------------------------------------------------------------------------
@pytest.mark.ros
@pytest.mark.processes
def test_a_follower_switched_to_another_source_at_4_s_follows_it_from_then_on(tmp_path, domain_id):
    out = tmp_path / "run"
    data = scenario_data(dict(FIG4, **SLOW_F2), {"graphs": [{"at": 4.0, "followers": MOVED}]})
    data["followers"][1]["speed"] = 0.6
    result = cmas_run(
        out,
        "--scenario",
        scenario_file(tmp_path, data),
        "--duration",
        SECONDS,
        "--speed",
        0,
        "--domain-id",
        domain_id,
        *ONE_PROCESS,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete", metrics["health"]
    stats = json.loads((out / "stats" / f"{F3}.json").read_text())
    assert stats["graph_switches"] == [{"graph": 1, "at": 4.0, "applied": 4.0, "changed": True}]
    assert json.loads((out / "stats" / f"{F1}.json").read_text())["graph_switches"][0]["changed"] is False
    team_log = (out / "logs" / "team.log").read_text().splitlines()  # one process: every node's log
    log = "\n".join(line for line in team_log if f"[{F3}.controller]" in line)
    assert log.count("graph switch at t=") == 1 and "hears follower_2 (1)" in log

    team = team_of(out)
    f3 = team.agents[F3]
    steps = [k for k in range(len(f3.t) - 1) if f3.healthy[k] and f3.healthy[k + 1]]
    assert len(steps) >= SECONDS / PERIOD - 3, "healthy from the first states on (at most the start-up wait)"
    before = [k for k in steps if f3.t[k] < 4.0 - 1e-9]
    after = [k for k in steps if f3.t[k] >= 4.0 - 1e-9]
    assert len(before) >= 190 and len(after) >= 290
    assert all(reproduced_from(team, F3, k, F1) for k in before), "before the switch: follower_1's states"
    assert all(reproduced_from(team, F3, k, F2) for k in after), "from 4 s: follower_2's, from the speed it had"
    assert not any(reproduced_from(team, F3, k, F1) for k in after), "and never follower_1's again"
    # what that does: follower_3's speed leaves follower_1's (the leader's) for follower_2's
    v1, v2, v3 = (team.agents[f].consensus[:, 1] for f in (F1, F2, F3))
    assert abs(v3[-1] - v2[-1]) < 0.2 * abs(v3[-1] - v1[-1]), (v1[-1], v2[-1], v3[-1])
    check = cmas("replay", out / "bag", "--check-controller")  # the switch replayed by the follower's own core
    assert check.returncode == 0 and "not checked" not in check.stdout, check.stdout + check.stderr


@pytest.mark.ros
@pytest.mark.processes
def test_a_jointly_connected_schedule_runs_complete_and_the_team_converges(tmp_path, domain_id):
    """A and B alternate every second; neither is connected alone, every 2 s window holds both.
    The leader starts on its reference, so what converges is the followers' consensus."""
    from cmas_tools.analysis.team_series import SPEED_SETTLE_MPS

    out = tmp_path / "run"
    data = scenario_data(A, JOINT, duration=float(SECONDS))
    data["leader"]["pose"] = [2.0, 0.0, 1.5707963267948966]  # the reference's start
    result = cmas_run(
        out, "--scenario", scenario_file(tmp_path, data), "--speed", 0, "--domain-id", domain_id, *ONE_PROCESS
    )
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete", metrics["health"]
    assert not any("predicted_heading_lag" in m for m in metrics["followers"].values()), (
        "no one steady lag to predict for a switching graph"
    )
    for f in (F1, F2, F3, F4, F5):
        switches = json.loads((out / "stats" / f"{f}.json").read_text())["graph_switches"]
        assert [(s["at"], s["applied"]) for s in switches] == [(float(k), float(k)) for k in range(1, SECONDS)], f

    team = team_of(out)
    leader = team.agents[team.leader]
    # converges: the largest speed disagreement with the leader shrinks over every window, to below
    # the settling threshold at the end
    worst = []
    for start in range(0, SECONDS + 1, 2):
        k0 = int(np.argmin(np.abs(leader.t - min(start, leader.t[-1]))))
        worst.append(max(abs(team.agents[f].consensus[k0, 1] - leader.consensus[k0, 1]) for f in team.followers))
    assert all(b < a for a, b in zip(worst, worst[1:])), worst
    assert max(abs(m["final_speed_error"]) for m in metrics["followers"].values()) < SPEED_SETTLE_MPS
    # a follower cut off (follower_1 and follower_3 in B: [1, 2), [3, 4), ...) holds: no turn, its speed kept
    for f in (F1, F3):
        a = team.agents[f]
        for start in range(1, SECONDS, 2):
            held = (a.t >= start - 1e-9) & (a.t < start + 1 - 1e-9)
            assert held.sum() == 50 and a.healthy[held].all(), (f, start)
            assert np.all(a.command[held, 1] == 0.0), (f, start, a.command[held, 1])
            assert np.all(a.consensus[held, 1] == a.consensus[held, 1][0]), (f, start)
        turning = (a.t >= 2.0) & (a.t < 3.0)
        assert np.any(a.command[turning, 1] != 0.0), "and turns again once it hears someone"
