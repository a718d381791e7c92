"""The team as a team on the real DDS path: the formation scenario, the crossing scenario with
its sensor impaired, and the paper protocol with the leader observer, each a lockstep ``cmas run``
read back from its ``metrics.json``."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
import yaml
from support import CMAS, SCENARIOS, cmas_run, next_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.processes, pytest.mark.slow]


def run(tmp_path: Path, scenario: Path, *args) -> dict:
    out = tmp_path / "run"
    # one process: the same nodes and topics as a process per robot (tests/tools/test_layouts.py)
    result = cmas_run(
        out, "--scenario", scenario, "--speed", 0, "--layout", "one-process", "--domain-id", next_domain_id(), *args
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads((out / "bag" / "metrics.json").read_text())


def test_the_formation_holds_every_place_and_no_robot_comes_closer_than_the_limit(tmp_path):
    """Five followers to their places within 5 cm, follower_3 to 5 two hops from the leader's
    messages, their estimates of the leader right; no pair closer than 0.3 m, no collision."""
    metrics = run(tmp_path, SCENARIOS / "formation.yaml", "--duration", 12)
    assert metrics["status"] == "complete"
    for follower, figures in metrics["formation"].items():
        assert figures["final_error"] < 0.05, (follower, figures)
        assert figures["settling_time"] is not None and figures["settling_time"] < 8.0, (follower, figures)
    for follower in ("follower_3", "follower_4", "follower_5"):
        assert metrics["estimates"][follower]["rms_position_error_second_half"] < 1e-6
    safety = metrics["safety"]
    assert safety["collisions"] == 0 and safety["limit_held"] and safety["min_distance"] >= 0.3
    assert set(safety["filters"]) == {"leader", *metrics["formation"]}
    check = subprocess.run(
        [str(CMAS), "replay", str(tmp_path / "run" / "bag"), "--check-controller"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert check.returncode == 0 and "not checked" not in check.stdout, check  # every agent, filter and all


def test_robots_swapping_sides_and_one_aimed_at_an_obstacle_never_touch_with_their_sensing_late_and_lossy(
    tmp_path,
):
    """The crossing scenario with what each robot senses 0.2 s old and 30 % of its readings not
    refreshed: the pairs meeting head-on swerve or stop, follower_3 goes round the obstacle."""
    data = yaml.safe_load((SCENARIOS / "crossing.yaml").read_text())
    data["safety"].update(sensing_delay=0.2, sensing_loss=0.3, sensing_seed=7)
    scenario = tmp_path / "crossing-late.yaml"
    scenario.write_text(yaml.safe_dump(data))
    metrics = run(tmp_path, scenario, "--duration", 20)
    safety = metrics["safety"]
    assert metrics["status"] == "complete"
    assert safety["collisions"] == 0 and safety["contact_steps"] == 0 and safety["obstacle_collisions"] == 0
    assert safety["limit_held"] and safety["min_distance"] >= 0.3, safety
    assert safety["min_obstacle_clearance"] > 0
    assert safety["changed_fraction"] > 0.01  # the filter did the work: the nominal commands collide
    check = subprocess.run(
        [str(CMAS), "replay", str(tmp_path / "run" / "bag"), "--check-controller"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert check.returncode == 0 and "not checked" not in check.stdout, check  # the reports' ages and all


def test_a_team_of_different_robots_keeps_the_clearance_between_their_bodies(tmp_path):
    """The crossing scenario with follower_1 and follower_2, who meet head-on, as TurtleBot3 Waffles
    (0.306 m across, 0.26 m/s, 1.82 rad/s) among Burgers: every pair keeps the clearance
    min_distance - footprint = 0.122 m between its bodies (two Waffles 0.428 m between centres, a
    Waffle and a Burger 0.364 m), no contact by the simulator's sum of radii."""
    data = yaml.safe_load((SCENARIOS / "crossing.yaml").read_text())
    for follower in data["followers"][:2]:
        follower.update(footprint=0.306, limits={"v_max": 0.26, "omega_max": 1.82})
    scenario = tmp_path / "crossing-waffles.yaml"
    scenario.write_text(yaml.safe_dump(data))
    metrics = run(tmp_path, scenario, "--duration", 12)
    safety = metrics["safety"]
    assert metrics["status"] == "complete"
    assert safety["footprint"] == [0.178, 0.306, 0.306, 0.178, 0.178]
    assert safety["collisions"] == 0 and safety["contact_steps"] == 0 and safety["obstacle_collisions"] == 0
    assert safety["min_gap_limit"] == pytest.approx(0.122) and safety["min_gap"] >= 0.122, safety
    assert safety["limit_held"] and safety["infeasible_steps"] == 0
    assert safety["filters"]["follower_1"]["changed"] > 0 and safety["filters"]["follower_2"]["changed"] > 0
    check = subprocess.run(
        [str(CMAS), "replay", str(tmp_path / "run" / "bag"), "--check-controller"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert check.returncode == 0 and "not checked" not in check.stdout, check  # each robot sensed by its id


def test_the_paper_protocol_with_the_observer_has_no_steady_heading_lag(tmp_path):
    """The paper scenario (Fig. 4's graph) with observer: {gain: 5}: the followers' heading lag,
    0.10 / 0.20 rad without it, falls below 0.01 rad."""
    data = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    data["observer"] = {"gain": 5.0}
    scenario = tmp_path / "paper-observer.yaml"
    scenario.write_text(yaml.safe_dump(data))
    metrics = run(tmp_path, scenario, "--duration", 20)
    lags = {f: figures["heading_lag"] for f, figures in metrics["followers"].items()}
    predicted = {f: figures["predicted_heading_lag"] for f, figures in metrics["followers"].items()}
    assert max(abs(p) for p in predicted.values()) > 0.15  # what eq. (30) alone would leave
    assert max(abs(lag) for lag in lags.values()) < 0.01, lags
    check = subprocess.run(
        [str(CMAS), "replay", str(tmp_path / "run" / "bag"), "--check-controller"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert check.returncode == 0, check.stdout + check.stderr  # every agent reproduced, the observer's too
    assert "follower_3" in check.stdout and "not checked" not in check.stdout
