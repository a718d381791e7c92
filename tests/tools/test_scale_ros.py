"""A hundred robots on the real DDS path: a generated 100-robot team (``cmas scenario generate
--followers 99 --graph random-tree``) runs a short lockstep mission in one process with every
message recorded, and its leader is the team offline's bit for bit (it hears no follower)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import cmas, cmas_run, next_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.processes, pytest.mark.slow]


def test_a_generated_100_robot_team_runs_lockstep_in_one_process_with_nothing_lost(tmp_path):
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.analysis.team_offline import figures_from_metrics, simulate_team, team_figures, team_model
    from cmas_tools.bag.reader import open_bag, topic_counts
    from cmas_tools.scenario import load_scenario

    scenario = tmp_path / "team100.yaml"
    made = cmas("scenario", "generate", "--followers", 99, "--graph", "random-tree", "--seed", 3, "--out", scenario)
    assert made.returncode == 0, made.stderr
    out = tmp_path / "run"
    result = cmas_run(out, "--scenario", scenario, "--speed", 0, "--duration", 1, "--domain-id", next_domain_id())
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete" and len(metrics["followers"]) == 99
    assert metrics["recording"]["lost"] == {} and metrics["recording"]["unsent"] == {}
    assert metrics["health"]["lost"] == {}
    sent: dict[str, int] = {}
    for stats in (out / "stats").glob("*.json"):
        sent.update(json.loads(stats.read_text()).get("published", {}))
    no_stop = {"/cmas/stop": 0}  # the team-wide stop's topic, recorded from the start, nothing sent on it
    assert topic_counts(open_bag(out / "bag")) == sent | no_stop, "the bag holds every message every node sent"
    batch = simulate_team(team_model(load_scenario(scenario), 1.0), 1)
    team = read_team(open_bag(out / "bag"))
    leader = team.agents[team.leader]
    assert np.array_equal(leader.pose, batch.pose[0, 0]) and np.array_equal(leader.command, batch.command[0, 0])
    ros = figures_from_metrics(metrics)
    assert json.loads(json.dumps(team_figures(batch)))["leader"] == ros["leader"], "every leader figure, exactly"
