"""``simulator: mujoco``: the scenario key and ``cmas run --simulator``, refused when misspelt,
and a short lockstep mission on the physics backend that completes and records the truth, with
the team's /tf and /tf_static readable as the standard tf2_msgs type."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from support import PAPER, SCENARIOS, cmas_run, cmas_run_in_process

from cmas_tools.bag.reader import open_bag, topic_counts
from cmas_tools.scenario import ScenarioError, load_scenario

REAL_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"  # Jazzy's tf2_msgs/msg/TFMessage


def test_a_misspelt_simulator_names_the_file_the_field_and_the_choices(tmp_path):
    data = yaml.safe_load(PAPER.read_text())
    path = tmp_path / "typo.yaml"
    path.write_text(yaml.safe_dump(data | {"simulator": "mujoko"}))
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value) == f"{path}: simulator: expected one of kinematic, mujoco, got 'mujoko'"
    assert load_scenario(PAPER).simulator == "kinematic"
    path.write_text(yaml.safe_dump(data | {"simulator": "mujoco"}))
    assert load_scenario(path).simulator == "mujoco"


@pytest.mark.parametrize(
    "section, error",
    [
        ({"friction": 0}, "mujoco.friction: expected a positive number up to 10, got 0"),
        ({"frction": 1}, "mujoco.frction: unknown key (did you mean 'friction'?); allowed: friction"),
    ],
)
def test_a_bad_friction_names_the_field(tmp_path, section, error):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(yaml.safe_load(PAPER.read_text()) | {"simulator": "mujoco", "mujoco": section}))
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value) == f"{path}: {error}"


def test_the_simulator_gets_the_backend_and_the_friction(tmp_path):
    from cmas_tools.launch.parameters import node_parameters

    path = tmp_path / "ice.yaml"
    path.write_text(
        yaml.safe_dump(yaml.safe_load(PAPER.read_text()) | {"simulator": "mujoco", "mujoco": {"friction": 0.02}})
    )
    simulator = node_parameters(load_scenario(path), tmp_path, None, 1.0)["/simulator"]["ros__parameters"]
    assert (simulator["simulator"], simulator["friction"]) == ("mujoco", 0.02)
    default = node_parameters(load_scenario(PAPER), tmp_path, None, 1.0)["/simulator"]["ros__parameters"]
    assert (default["simulator"], default["friction"]) == ("kinematic", 1.0)


def test_cmas_run_refuses_an_unknown_simulator(tmp_path, capsys):
    result = cmas_run_in_process(capsys, tmp_path / "run", "--simulator", "gazebo")
    assert result.returncode == 1
    assert "--simulator: invalid choice: 'gazebo' (choose from 'kinematic', 'mujoco')" in result.stderr


@pytest.mark.ros
def test_a_lockstep_mission_on_mujoco_completes_and_records_the_ground_truth(tmp_path, domain_id):
    out = tmp_path / "run"
    scenario = SCENARIOS / "paper-limited.yaml"
    result = cmas_run(
        out, "--scenario", scenario, "--simulator", "mujoco", "--duration", 2, "--speed", 0, "--domain-id", domain_id
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "run: simulator mujoco: figures from odom: the wheel-encoder odometry" in result.stdout
    robots = load_scenario(scenario).robot_ids
    counts = topic_counts(open_bag(out / "bag"))
    for robot in robots:  # one odometry and one true pose per control step, t = 0 to 2 s
        assert counts[f"/{robot}/ground_truth"] == counts[f"/{robot}/odom"] == 101
    simulator = json.loads((out / "stats" / "simulator.json").read_text())
    assert simulator["simulator"] == "mujoco" and simulator["completed"]
    assert sum(simulator["commands_missing"].values()) == 0
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete"
    figures = metrics["simulator"]
    assert figures["backend"] == "mujoco" and set(figures["odometry_drift"]) == set(robots)
    for robot, drift in figures["odometry_drift"].items():  # no slip to speak of: millimetres, not zero
        assert 0 < drift["final"] <= drift["max"] < 0.02, robot
        assert drift["final"] == pytest.approx(simulator["odometry_drift"][robot]["final"], abs=1e-9)
    # the leader's figures by its odometry and by its true pose are close, and not the same
    true, by_odom = figures["leader_true"], metrics["leader"]
    assert true["rms_x"] != by_odom["rms_x"]
    assert true["rms_x"] == pytest.approx(by_odom["rms_x"], abs=0.01)
    assert true["rms_y"] == pytest.approx(by_odom["rms_y"], abs=0.01)
    check_frames(out / "bag", robots)


def check_frames(bag: Path, robots: list[str]) -> None:
    """/tf and /tf_static decode as the standard tf2_msgs/msg/TFMessage (rosbags' own Jazzy
    types, the real type hash on the channel): REP 105 frames, /tf the odometry's poses and the
    wheels' joints, and each robot's URDF recorded."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with (bag / "bag_0.mcap").open("rb") as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}
    for topic in ("/tf", "/tf_static"):
        assert channels[topic].metadata["topic_type_hash"] == REAL_HASH
    assert "durability: transient_local" in channels["/tf_static"].metadata["offered_qos_profiles"]
    typestore = get_typestore(Stores.ROS2_JAZZY)  # no cmas type registered: the standard ones only
    odom, tf, wheels, static, urdf = {}, {}, {}, [], {}
    topics = ("/tf", "/tf_static", *(f"/{r}/{t}" for r in robots for t in ("odom", "robot_description")))
    with AnyReader([bag], default_typestore=typestore) as reader:
        for connection, _, raw in reader.messages(connections=[c for c in reader.connections if c.topic in topics]):
            m = reader.deserialize(raw, connection.msgtype)
            if connection.topic == "/tf_static":
                static.append(m)
            elif connection.topic == "/tf":
                for x in m.transforms:
                    key = (x.child_frame_id, x.header.stamp.sec, x.header.stamp.nanosec)
                    shelf = wheels if "wheel" in x.child_frame_id else tf
                    shelf[key] = (x.header.frame_id, x.transform.translation.x, x.transform.translation.y)
            elif connection.topic.endswith("robot_description"):
                urdf[connection.topic.split("/")[1]] = m.data
            else:
                key = (m.child_frame_id, m.header.stamp.sec, m.header.stamp.nanosec)
                odom[key] = (m.header.frame_id, m.pose.pose.position.x, m.pose.pose.position.y)
    assert len(static) == 1
    pairs = {(x.header.frame_id, x.child_frame_id) for x in static[0].transforms}
    assert {("world", f"{r}/odom") for r in robots} | {
        (f"{r}/base_footprint", f"{r}/base_link") for r in robots
    } <= pairs
    assert tf == odom and len(tf) == 101 * len(robots)
    assert {(v[0], k[0]) for k, v in tf.items()} == {(f"{r}/odom", f"{r}/base_footprint") for r in robots}
    assert len(wheels) == 2 * 101 * len(robots) and {v[0] for v in wheels.values()} == {
        f"{r}/base_link" for r in robots
    }
    assert set(urdf) == set(robots) and all(f'<link name="{r}/wheel_left_link">' in urdf[r] for r in robots)
