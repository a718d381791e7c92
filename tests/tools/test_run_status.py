"""A run's status and health counts from its nodes' statistics (cmas_tools.analysis.run_status)."""

from __future__ import annotations

import copy
import json

import pytest

from cmas_tools.analysis.report import status_markdown
from cmas_tools.analysis.run_status import (
    NOTHING_REQUIRED,
    Required,
    exit_code,
    read_run_record,
    read_stats,
    recording_balance,
    run_health,
    run_status,
    status_lines,
)

ROBOTS = ["leader", "follower_1"]
CLEAN = {
    "simulator": {
        "node": "/simulator",
        "published": {"/clock": 11, "/leader/odom": 51, "/follower_1/odom": 51},
        "sim_time": 1.0,
        "completed": True,
        "speed": 0.0,
        "commands_received": {r: 50 for r in ROBOTS},
        "commands_missing": {r: 0 for r in ROBOTS},
        "extra_commands": {r: 0 for r in ROBOTS},
        "bad_commands": {r: 0 for r in ROBOTS},
        "control_steps": 51,
        "late_steps": 0,
        "max_lag_s": 0.0,
        "real_time_factor": 4.2,
    },
    "recorder": {"/clock": 11, "/leader/odom": 51},
    **{
        r: {
            "node": f"/{r}/controller",
            "published": {f"/{r}/cmd_vel": 51, f"/{r}/state": 51},
            "watchdog_stops": 0,
            "watchdog_stop_stamps": [],
            "odom_stalls": 1,
            "odom_stall_stamps": [1.0],  # the stall after the end of the mission: the simulator is done
        }
        for r in ROBOTS
    },
}


def stats(edit=None) -> dict:
    data = copy.deepcopy(CLEAN)
    if edit is not None:
        edit(data)
    return data


def status_of(
    data: dict, recording: dict | None = None, outcome: str | None = "complete", required: Required = NOTHING_REQUIRED
) -> tuple[str, dict]:
    health = run_health(data, recording, outcome, required=required)
    return run_status(health), health


def test_a_clean_run_is_complete_and_exits_0():
    status, health = status_of(stats())
    assert status == "complete" and health["reasons"] == []
    assert health["odom_stalls"] == {}, "a stall at the mission's end is no stall during it"
    assert health["real_time_factor"] == 4.2 and health["late_steps"] == 0
    assert exit_code(status) == 0
    assert status_lines(status, health) == ["status: complete", "pace: as fast as the nodes answer, x4.2 reached"]


@pytest.mark.parametrize(
    "edit, key, named",
    [
        (lambda d: d["simulator"]["commands_missing"].update(follower_1=3), "commands_missing", "follower_1 3"),
        (lambda d: d["simulator"]["extra_commands"].update(leader=1), "extra_commands", "leader 1"),
        (lambda d: d["simulator"]["bad_commands"].update(leader=2), "bad_commands", "leader 2"),
        (
            lambda d: d["follower_1"].update(watchdog_stops=1, watchdog_stop_stamps=[0.4]),
            "watchdog_stops",
            "follower_1 1",
        ),
        (
            lambda d: d["follower_1"].update(stale_neighbour_stops={"leader": 4}),
            "stale_neighbour_stops",
            "follower_1 4",
        ),
        (lambda d: d.pop("follower_1"), "missing_stats", "follower_1"),
    ],
    ids=["commands missing", "extra commands", "bad commands", "watchdog stop", "stale neighbour", "missing stats"],
)
def test_each_count_makes_the_run_degraded_and_names_what(edit, key, named):
    status, health = status_of(stats(edit))
    assert status == "degraded"
    (reason,) = health["reasons"]
    assert reason.startswith(f"{key}: ") and named in reason, reason
    assert exit_code(status) == 2 and exit_code(status, allow_degraded=True) == 0
    lines = status_lines(status, health)
    assert lines[0] == "status: degraded" and any(named in line for line in lines[1:]), lines
    assert any(line.strip().startswith("real_time_factor: ") for line in lines), "the counts follow"


def test_a_watchdog_stop_at_the_end_of_the_mission_is_not_counted():
    data = stats(lambda d: d["leader"].update(watchdog_stops=2, watchdog_stop_stamps=[0.5, 1.0]))
    status, health = status_of(data)
    assert health["watchdog_stops"] == {"leader": 1} and status == "degraded"


def test_stalls_a_lockstep_agent_only_logged_are_shown_but_change_nothing():
    status, health = status_of(stats(lambda d: d["leader"].update(odom_stalls=2, odom_stall_stamps=[0.3, 1.0])))
    assert status == "complete" and health["odom_stalls"] == {"leader": 1}


def test_lost_is_never_negative_and_unsent_is_counted_apart():
    balance = recording_balance({"/a": 10, "/b": 5, "/c": 3}, {"/a": 8, "/b": 7, "/c": 3, "/d": 1})
    assert balance == {"lost": {"/a": 2}, "unsent": {"/b": 2}}
    for recording in ({"lost": {"/a": 2}, "unsent": {}}, {"lost": {}, "unsent": {"/b": 2}}):
        status, health = status_of(stats(), recording)
        assert status == "degraded" and len(health["reasons"]) == 1, health["reasons"]


@pytest.mark.parametrize("outcome", ["interrupted", "failed", "contaminated"])
def test_the_runners_outcome_comes_first(outcome):
    status, health = status_of(stats(lambda d: d["simulator"]["commands_missing"].update(leader=1)), outcome=outcome)
    assert status == outcome and health["commands_missing"] == {"leader": 1}, "the counts are kept"
    assert exit_code(status, allow_degraded=True, interrupt_code=143) == (143 if outcome == "interrupted" else 2)


def test_without_a_known_outcome_the_simulator_decides():
    assert status_of(stats(), outcome=None)[0] == "complete"
    assert status_of(stats(lambda d: d["simulator"].update(completed=False)), outcome=None)[0] == "interrupted"
    assert status_of({}, outcome=None)[0] == "unknown"


def test_a_simulator_that_stopped_early_is_no_complete_run():
    status, health = status_of(stats(lambda d: d["simulator"].update(completed=False, sim_time=0.5)))
    assert status == "degraded" and "before the mission's end" in health["reasons"][0]


def test_bad_arguments():
    with pytest.raises(ValueError, match="outcome: expected one of"):
        run_health(stats(), None, "done")
    with pytest.raises(ValueError, match="status: expected one of"):
        exit_code("fine")
    with pytest.raises(ValueError, match="interrupted"):
        exit_code("interrupted")


def test_read_stats(tmp_path):
    assert read_stats(None) == {} and read_stats(tmp_path / "missing") == {}
    for name, data in CLEAN.items():
        (tmp_path / f"{name}.json").write_text(json.dumps(data))
    assert read_stats(tmp_path) == CLEAN
    (tmp_path / "leader.json").write_text("{not json")
    with pytest.raises(ValueError, match="leader.json: not a readable statistics file"):
        read_stats(tmp_path)
    (tmp_path / "leader.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="leader.json: expected a JSON object"):
        read_stats(tmp_path)


EXTERNAL = {"kind": "external", "mission_start": 1.7e9, "mission_time": 1.0, "completed": True, "robots": ROBOTS}


def test_an_external_run_is_known_by_its_kind_not_by_a_simulator_record():
    """Beside external robots there is no simulator: the run's record (``run/run.json``) says how
    the mission went; a simulator's statistics that claim "external" make no external run."""
    agents = stats(lambda d: (d.pop("simulator"), d.pop("recorder")))
    health = run_health(agents, None, "complete", run=EXTERNAL)
    assert health["kind"] == "external" and health["missing_stats"] == [] and run_status(health) == "complete"
    assert status_lines("complete", health)[1].startswith("pace: the robots' own, on wall-clock time")
    short = run_health(agents, None, None, run=EXTERNAL | {"completed": False, "mission_time": 0.4})
    assert run_status(short) == "interrupted" and short["sim_time"] == 0.4
    assert run_health(stats(lambda d: d.pop("follower_1")), run=EXTERNAL)["missing_stats"] == ["follower_1"]
    claimed = stats(lambda d: d["simulator"].update(external=True, commands_received={}))
    assert run_health(claimed, None, "complete")["kind"] == "simulated"
    assert run_health(agents, None, "complete")["missing_stats"] == ["simulator"], "no record: a simulated run"


def test_the_team_stop_is_a_status_of_its_own_and_says_who_stopped_when():
    stopped = stats(lambda d: [d[r].update(team_stop=0.62) for r in ROBOTS])
    status, health = status_of(stopped, outcome="stopped")
    assert status == "stopped" and exit_code(status) == 2
    assert health["team_stop"] == {"leader": 0.62, "follower_1": 0.62}
    lines = status_lines(status, health)
    assert lines[0] == "status: stopped"
    assert any(line.strip().startswith("- team_stop: leader at t=0.62 s, follower_1 at t=0.62 s") for line in lines)
    assert status_of(stopped, outcome="complete")[0] == "degraded", "a stop the runner did not see is a reason"
    incomplete = stats(lambda d: (d["simulator"].update(completed=False), d["leader"].update(team_stop=0.5)))
    assert status_of(incomplete, outcome=None)[0] == "stopped"


def test_read_run_record(tmp_path):
    assert read_run_record(None) is None and read_run_record(tmp_path) is None
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run.json").write_text(json.dumps(EXTERNAL))
    assert read_run_record(tmp_path) == EXTERNAL
    (tmp_path / "run" / "run.json").write_text(json.dumps({"kind": "gazebo"}))
    with pytest.raises(ValueError, match=r"run.json: kind: expected one of simulated, external, got 'gazebo'"):
        read_run_record(tmp_path)
    (tmp_path / "run" / "run.json").write_text("{not json")
    with pytest.raises(ValueError, match="run.json: not a readable run record"):
        read_run_record(tmp_path)


def test_the_report_section_shows_status_reasons_and_counts():
    status, health = status_of(stats(lambda d: d["simulator"]["commands_missing"].update(follower_1=1)))
    text = "\n".join(status_markdown({"status": status, "health": health}))
    assert "## Status" in text and "**degraded**" in text
    assert "- commands_missing: follower_1 1" in text and "| commands_missing | follower_1 1 |" in text
    assert "**unknown**" in "\n".join(status_markdown({}))


def late(steps: int, of: int = 500, speed: float = 1.0):
    return lambda d: d["simulator"].update(late_steps=steps, control_steps=of, speed=speed, max_lag_s=0.25)


def test_late_steps_are_reported_and_judge_nothing_unless_the_pace_is_required():
    """A lockstep run behind real time computes the nominal result: its pace is a line of the
    summary, not a reason; with ``require_pace`` the same shortfall degrades it (exit 2)."""
    status, health = status_of(stats(late(200)))
    assert status == "complete" and health["reasons"] == [] and health["late_steps"] == 200
    assert exit_code(status) == 0
    assert status_lines(status, health) == [
        "status: complete",
        "pace: x1 asked, x4.2 reached; 200 of 500 control steps late, worst lag 0.25 s (not held)",
    ]
    status, health = status_of(stats(late(200)), required=Required(pace=True))
    assert status == "degraded" and exit_code(status) == 2
    (reason,) = health["reasons"]
    assert reason.startswith("pace: 200 of 500 control steps") and "real time x1" in reason, reason
    assert "(not held, required)" in status_lines(status, health)[1]


def test_a_few_late_steps_still_hold_the_pace():
    """Under 1 % of the steps late (a scheduling hiccup on a shared machine) holds the pace asked;
    just over it does not (what ``require_pace`` judges)."""
    status, health = status_of(stats(late(5)), required=Required(pace=True))
    assert status == "complete" and health["late_steps"] == 5 and health["reasons"] == []
    assert status_lines(status, health)[1].endswith("(held, required)")
    status, health = status_of(stats(late(6)), required=Required(pace=True))
    assert status == "degraded" and health["reasons"][0].startswith("pace: 6 of 500")


@pytest.mark.parametrize("speed", [0.0, None], ids=["--speed 0", "no simulator"])
def test_a_run_without_a_pace_to_hold_is_never_short_of_it(speed):
    """``--speed 0`` (as fast as the nodes answer) or no simulator statistics (external robots):
    nothing to hold, whatever the late count says."""
    status, health = status_of(stats(late(400, speed=speed)), required=Required(pace=True))
    assert status == "complete" and health["reasons"] == [], health["reasons"]


def test_run_parameters_of_a_damaged_params_file_are_one_clear_error(tmp_path):
    """bag/run/params.yaml whose node entries are not {ros__parameters: {...}}: a BagError naming
    the file and the node (replay --check-controller used to end in an AttributeError)."""
    from types import SimpleNamespace

    from cmas_tools.analysis.run_metrics import run_parameters
    from cmas_tools.bag.reader import BagError

    (tmp_path / "run").mkdir()
    params = tmp_path / "run" / "params.yaml"
    bag = SimpleNamespace(folder=tmp_path)
    params.write_text("/leader/controller:\n  ros__parameters: {controller: convex}\n")
    assert run_parameters(bag) == {"/leader/controller": {"controller": "convex"}}
    for bad in ("x: 1\n", "x: {ros__parameters: [1, 2]}\n"):
        params.write_text(bad)
        with pytest.raises(BagError, match=r"params\.yaml: x: expected \{ros__parameters"):
            run_parameters(bag)


def test_stale_neighbour_stops_the_experiment_made_are_no_reason():
    """A follower whose inbound states the scenario impairs ("network" in its statistics), or
    whose stale source died in a fault, stops by design: counted nowhere as a reason."""
    impaired = stats(lambda d: d["follower_1"].update(stale_neighbour_stops={"leader": 4}, network=[]))
    assert status_of(impaired) == ("complete", status_of(impaired)[1])
    assert status_of(impaired)[1]["stale_neighbour_stops"] == {}
    data = stats(lambda d: d["follower_1"].update(stale_neighbour_stops={"leader": 4}))
    fault = {"node": "leader", "died_at": 0.3, "missing_steps": 0, "rejoined_at": 0.6}
    health = run_health(data, None, "complete", [fault])
    assert health["stale_neighbour_stops"] == {} and run_status(health) == "recovered"


@pytest.mark.parametrize(
    "safety, shortfall",
    [
        (
            {"min_distance": 0.27, "collisions": 0, "min_distance_limit": 0.3, "limit_held": False},
            "closest pair 0.270 m, the filter's limit 0.3 m",
        ),
        ({"min_distance": 0.1, "collisions": 2}, "2 collision(s)"),
        ({"min_distance": 0.5, "collisions": 0, "obstacle_collisions": 1}, "1 collision(s) with an obstacle"),
        (
            {"min_gap": None, "collisions": 1, "min_gap_limit": 0.122, "limit_held": False},
            "1 collision(s); closest bodies not measured apart, the filter's clearance 0.122 m",
        ),
    ],
)
def test_a_safety_breach_is_reported_and_degrades_only_a_run_that_required_safety(safety, shortfall):
    """The summary always has the safety line; ``--require-safety`` makes a breach (a collision,
    the filter's limit not held) a reason: degraded, exit 2. A run that kept its limit stays complete."""
    reported = run_health(stats(), None, "complete", safety=safety)
    assert reported["safety_shortfall"] == shortfall and run_status(reported) == "complete"
    required = run_health(stats(), None, "complete", required=Required(safety=True), safety=safety)
    assert run_status(required) == "degraded" and exit_code("degraded") == 2
    assert required["reasons"] == [f"safety: {shortfall} (--require-safety)"]
    held = {"min_distance": 0.35, "collisions": 0, "min_distance_limit": 0.3, "limit_held": True}
    kept = run_health(stats(), None, "complete", required=Required(safety=True), safety=held)
    assert kept["safety_shortfall"] is None and run_status(kept) == "complete"
