"""Scheduled faults: a scenario's ``faults:`` (kill, silence), ``cmas run --respawn``.

One lockstep run of the shipped ``paper-faults`` scenario (8 s simulated at --speed 0, about 30 s
of wall time) serves both ROS-path tests: follower_3 is killed at 3 s and restarted, the edge
leader -> follower_2 is silenced during [2, 5) s; the two are on separate branches of the graph
(follower_3 hears follower_1; follower_5 hears follower_2). Bad entries are refused without ROS.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from support import SCENARIOS, cmas_run

FAULTS = SCENARIOS / "paper-faults.yaml"
SECONDS = 8


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory):
    from support import next_domain_id

    out = tmp_path_factory.mktemp("faults") / "run"
    result = cmas_run(
        out, "--scenario", FAULTS, "--respawn", "--duration", SECONDS, "--speed", 0, "--domain-id", next_domain_id()
    )
    return out, result


def test_a_killed_follower_is_restarted_and_back_in_consensus(fault_run):
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.analysis.team_series import consensus_errors
    from cmas_tools.bag.reader import open_bag

    out, result = fault_run
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "recovered", metrics["health"]
    assert result.stdout.count("run: status: recovered") == 1
    # its successor's statistics against its successor's messages; the dead process's kept apart
    recording = metrics["recording"]
    assert not any(t.startswith("/follower_3/") for t in {**recording["lost"], **recording["unsent"]}), recording
    before = recording["recorded_before_restart"]
    assert before["/follower_3/state"] > 0 and before["/follower_3/state"] < recording["recorded"]["/follower_3/state"]
    assert (out / "logs" / "follower_3.restart-1.log").is_file()
    (fault,) = metrics["faults"]
    assert fault["node"] == "follower_3" and 3.0 - 0.05 <= fault["died_at"] < fault["back_at"]  # its last state
    assert fault["runner_clock_at_death"] <= fault["restarted_at"]
    # the lockstep steps without its command fall in its death's gap: counted apart, not degrading
    assert "follower_3" not in metrics["health"]["commands_missing"]
    assert metrics["health"]["fault_steps"].get("follower_3", 0) <= fault["missing_steps"]
    assert fault["time_to_rejoin"] == pytest.approx(fault["rejoined_at"] - fault["died_at"])
    # from the bag itself: follower_3 publishes again after its death, and ends in consensus
    team = read_team(open_bag(out / "bag"))
    err = consensus_errors(team, "follower_3")
    after = err.t >= fault["rejoined_at"] - 1e-9
    assert after.any() and np.all(np.abs(err.speed[after]) < 0.01)
    assert np.any(err.t > fault["died_at"] + 0.1)
    assert "rejoined consensus" in result.stdout


def test_a_silenced_leader_stops_its_follower_which_drives_again_after(fault_run):
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.bag.reader import open_bag

    out, result = fault_run
    scenario = yaml.safe_load(FAULTS.read_text())
    timeout, period = scenario["safety"]["neighbour_timeout"], 1.0 / scenario["rates"]["control"]
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    edge = metrics["network"]["edges"]["leader->follower_2"]
    assert edge["silenced"] == round((5.0 - 2.0) / period), edge
    team = read_team(open_bag(out / "bag"))
    f2 = team.agents["follower_2"]
    stopped = ~f2.healthy & (f2.command[:, 0] == 0.0)
    t_stop = f2.t[np.flatnonzero(stopped & (f2.t >= 2.0))[0]]
    assert 2.0 + timeout - 1e-9 <= t_stop <= 2.0 + timeout + period + 1e-9
    during = (f2.t >= t_stop) & (f2.t < 5.0)
    assert np.all(f2.command[during, 0] == 0.0) and not f2.healthy[during].any()
    # the leader's first state after the silence (stamped 5.0) is heard one or two steps later,
    # as DDS delivers it (team_offline's docstring: 4-16 % of decisions use a state two steps old)
    again = f2.t >= 5.0 + 2 * period + 1e-9
    assert f2.healthy[again].all() and np.any(f2.command[again, 0] != 0.0), f2.t[~f2.healthy & (f2.t >= 5.0)][:5]
    # downstream: follower_5 hears follower_2's speed 0 (its speed state falls while follower_2 stands)
    f5 = team.agents["follower_5"]
    falling = (f5.t > t_stop + 0.1) & (f5.t < 5.0)
    assert np.all(np.diff(f5.consensus[falling, 1]) < 0)


BASE = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())


@pytest.mark.parametrize(
    ("fault", "expected"),
    [
        ({"kill": "follower_9", "at": 3.0}, "faults[0].kill: unknown robot 'follower_9'"),
        ({"kill": "follower_1", "at": 100.0}, "faults[0].at: expected a time inside the mission"),
        ({"kill": "follower_1"}, "faults[0]"),
        ({"silence": {"from": "follower_3", "to": "follower_1"}, "start": 1, "end": 2}, "is not an edge"),
        (
            {"silence": {"from": "leader", "to": "follower_1"}, "start": 3, "end": 2},
            "faults[0].end: expected end > start",
        ),
        ({"silence": {"from": "leader", "to": "nobody"}, "start": 1, "end": 2}, "unknown robot 'nobody'"),
        ({"reboot": "leader"}, "faults[0]: expected a fault"),
    ],
)
def test_a_bad_fault_entry_is_a_one_line_error(fault, expected):
    from cmas_tools.scenario import ScenarioError, scenario_from_dict

    with pytest.raises(ScenarioError) as caught:
        scenario_from_dict({**BASE, "faults": [fault]}, Path("/x/faulty.yaml"))
    message = str(caught.value)
    assert expected in message and "\n" not in message and "faulty.yaml" in message


def test_the_report_of_a_recovered_run_keeps_its_faults(fault_run, tmp_path):
    """cmas report recomputes the figures from the bag with what cmas run knew beside it (its
    faults): the same status and the same fault figures as the run's metrics.json."""
    from cmas_tools.commands.report import make_report

    out, _ = fault_run
    recorded = json.loads((out / "bag" / "metrics.json").read_text())
    metrics, _ = make_report(out / "bag", tmp_path / "report")
    assert metrics["status"] == recorded["status"] == "recovered"
    assert metrics["faults"] == recorded["faults"]
    assert metrics["recording"]["lost"] == recorded["recording"]["lost"]
