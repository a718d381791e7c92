"""An external run whose leader's driver takes geometry_msgs/TwistStamped (as ROS 2 Jazzy's
diff_drive_controller), driven without a relay, and what that run leaves: its bag read by the
metrics and the replay check, its kind, the static transforms of the robots' odometry frames."""

from __future__ import annotations

import json
import math
import subprocess

import pytest
import yaml
from standin_run import run_beside_standin
from support import CMAS, SCENARIOS, next_domain_id

from cmas_tools.bag.reader import open_bag, read_messages, topic_types

ROBOTS = ("leader", "follower_1", "follower_2")


def stamped_leader() -> dict:
    """external-robots.yaml for 8 s, the leader's driver taking TwistStamped, without the safety
    filter (whose commands the replay check does not recompute)."""
    data = yaml.safe_load((SCENARIOS / "external-robots.yaml").read_text())
    data["name"] = "stamped-leader"
    data["duration"] = 8.0
    data["safety"]["filter"] = False
    data["external"]["robots"]["leader"]["cmd_vel_type"] = "TwistStamped"
    return data


@pytest.fixture(scope="module")
def stamped_run(tmp_path_factory):
    """The run (its result and folder) and the stand-in's report."""
    tmp_path = tmp_path_factory.mktemp("stamped")
    report = tmp_path / "standin.json"
    result, out = run_beside_standin(
        tmp_path, stamped_leader(), next_domain_id(), "--stamped", "leader", "--report", str(report), robots=ROBOTS
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return out, json.loads(report.read_text())


@pytest.mark.ros
@pytest.mark.processes
def test_a_robot_that_takes_twist_stamped_is_driven(stamped_run):
    out, standin = stamped_run
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete", metrics["health"]["reasons"]
    leader = metrics["leader"]
    assert leader["initial_position_error"] > 0.1 and leader["final_position_error"] < 0.01, leader
    assert standin["leader"]["commands"] > 100 and standin["leader"]["frame_ids"] == ["leader/base_link"]
    bag = open_bag(out / "bag")
    types = topic_types(bag)
    assert types["/leader/cmd_vel"] == "geometry_msgs/msg/TwistStamped"
    assert types["/follower_1/cmd_vel"] == "geometry_msgs/msg/Twist"
    odom = {(m.message.header.stamp.sec, m.message.header.stamp.nanosec) for m in read_messages(bag, ["/leader/odom"])}
    commands = [m.message for m in read_messages(bag, ["/leader/cmd_vel"])]
    decisions = sum(1 for _ in read_messages(bag, ["/leader/state"]))
    answering = [c for c in commands if (c.header.stamp.sec, c.header.stamp.nanosec) in odom]
    assert len(answering) >= decisions, "every decision is stamped with the odometry it answers"
    assert {c.header.frame_id for c in commands} == {"leader/base_link"}
    last = commands[-1]
    assert (last.twist.linear.x, last.twist.angular.z) == (0.0, 0.0) and last.header.stamp.sec > 0
    assert all(standin[r]["commands"] > 100 for r in ROBOTS), "the others take their Twist as before"


@pytest.mark.ros
@pytest.mark.processes
def test_the_run_says_its_kind_beside_the_bag(stamped_run):
    """No simulator record in the simulator's place: the run's kind and its mission are written
    beside the bag (run/run.json), and the status reads them."""
    out, _ = stamped_run
    record = json.loads((out / "bag" / "run" / "run.json").read_text())
    assert record["kind"] == "external" and record["completed"] is True and record["robots"] == list(ROBOTS)
    assert record["mission_time"] == pytest.approx(8.0) and record["mission_start"] > 1e9
    assert not (out / "stats" / "simulator.json").exists()
    health = json.loads((out / "bag" / "metrics.json").read_text())["health"]
    assert health["kind"] == "external" and health["mission_completed"] is True and health["missing_stats"] == []


@pytest.mark.ros
@pytest.mark.processes
def test_the_replay_check_takes_an_external_runs_odometry_as_its_agents_did(stamped_run, tmp_path):
    """Each robot's odometry starts at its own origin (odom_origin: its scenario pose, not the
    identity) and is stamped by the wall clock: the replayed controllers get it in the world frame
    and in mission time, as the agents did, and reproduce every recorded command."""
    out, _ = stamped_run
    scenario = yaml.safe_load((out / "bag" / "run" / "scenario.yaml").read_text())
    assert scenario["leader"]["pose"] != [0.0, 0.0, 0.0], "the leader's odometry frame is not the world frame"
    report = tmp_path / "check.json"
    check = subprocess.run(
        [str(CMAS), "replay", str(out / "bag"), "--check-controller", "--json", str(report)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0, check.stdout + check.stderr
    robots = {r["robot"]: r for r in json.loads(report.read_text())["robots"]}
    assert set(robots) == set(ROBOTS)
    for result in robots.values():
        assert result["compared"] > 100 and max(result["max_abs_dv"], result["max_abs_domega"]) <= 1e-9, result
        assert any("after the last decision" in note for note in result["notes"]), result  # the end's zeros


@pytest.mark.ros
@pytest.mark.processes
def test_each_robots_odometry_frame_is_placed_in_the_world_on_tf_static(stamped_run):
    """world -> <robot>/odom at the robot's odom_origin (its scenario pose), the frame its
    odometry is stamped in; nothing of odom -> base (the robots' drivers publish it)."""
    out, _ = stamped_run
    scenario = yaml.safe_load((out / "bag" / "run" / "scenario.yaml").read_text())
    poses = {scenario["leader"]["id"]: scenario["leader"]["pose"]} | {f["id"]: f["pose"] for f in scenario["followers"]}
    bag = open_bag(out / "bag")
    assert "/tf" not in topic_types(bag)
    transforms = [t for m in read_messages(bag, ["/tf_static"]) for t in m.message.transforms]
    placed = {t.child_frame_id: t for t in transforms}
    assert len(transforms) == len(ROBOTS) and set(placed) == {f"{r}/odom" for r in ROBOTS}
    for robot in ROBOTS:
        t = placed[f"{robot}/odom"]
        x, y, yaw = poses[robot]
        assert t.header.frame_id == "world"
        assert (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z) == (x, y, 0.0)
        q = t.transform.rotation
        assert math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z) == pytest.approx(yaw, abs=1e-12)
