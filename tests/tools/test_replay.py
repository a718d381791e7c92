"""``cmas replay``: republishes a bag whole, in order, with its recorded QoS; ``--check-controller``
reproduces every recorded command with fresh controllers and catches a changed gain."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from support import (
    GAINS,
    REPO_ROOT,
    SCENARIOS,
    assert_one_clear_error,
    cmas,
    copy_topics,
    in_process,
    spin_until,
    truncated_copy,
)

PAPER = SCENARIOS / "paper.yaml"
ROBOTS = ["leader"] + [f"follower_{i}" for i in range(1, 6)]


def mcap_messages(bag: Path) -> list[tuple[str, bytes]]:
    """(topic, CDR bytes) of every message in log-time order, read with the mcap library."""
    from mcap.reader import make_reader

    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        return [
            (channel.topic, bytes(message.data))
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=True)
        ]


def same_payload(received: bytes, recorded: bytes) -> bool:
    """Equal CDR, up to the zero padding DDS may add to reach a multiple of 4 bytes."""
    return (
        received[: len(recorded)] == recorded
        and not received[len(recorded) :].strip(b"\0")
        and len(received) - len(recorded) < 4
    )


def reader_qos(offered: dict):
    """A deep reliable reader, transient-local if the recorded writers were (then a reader that
    finishes matching late still gets what was published before: nothing to miss by a race)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    durability = (
        DurabilityPolicy.TRANSIENT_LOCAL if offered["durability"] == "transient_local" else DurabilityPolicy.VOLATILE
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=10_000, reliability=ReliabilityPolicy.RELIABLE, durability=durability
    )


def recorded_offers(bag: Path) -> dict[str, dict]:
    import yaml
    from mcap.reader import make_reader

    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        summary = make_reader(stream).get_summary()
    return {c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"])[0] for c in summary.channels.values()}


class _Recorder:
    """A raw callback keeping (source timestamp, topic, bytes): SingleThreadedExecutor passes the info."""

    def __init__(self, topic: str, sink: list):
        self.topic, self.sink = topic, sink

    def __call__(self, message, info):
        self.sink.append((info["source_timestamp"], self.topic, bytes(message)))


@pytest.mark.ros
@pytest.mark.processes
def test_replay_republishes_every_message_in_order_with_the_recorded_qos(run_folder, ros_context, executor, domain_id):
    from rclpy.node import Node

    from cmas_tools.bag.reader import message_class

    bag = run_folder / "bag"
    expected = mcap_messages(bag)
    from mcap.reader import make_reader

    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        summary = make_reader(stream).get_summary()
    types = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert "/clock" in types and len(types) == 29  # with /tf, /tf_static, /cmas/stop and each robot's robot_description
    recorded_qos = recorded_offers(bag)

    node = Node("replay_counter", context=ros_context)
    executor.add_node(node)
    received: list = []
    for topic, type_name in types.items():
        node.create_subscription(
            message_class(type_name), topic, _Recorder(topic, received), reader_qos(recorded_qos[topic]), raw=True
        )
    player = subprocess.Popen(
        [
            str(REPO_ROOT / "scripts" / "cmas"),
            "replay",
            str(bag),
            "--domain-id",
            str(domain_id),
            "--wait-for-subscribers",
            "30",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert spin_until(executor, lambda: node.count_publishers("/leader/odom") > 0, 30), "the player never appeared"
        for topic in ("/leader/odom", "/clock", "/follower_3/state"):
            offered = node.get_publishers_info_by_topic(topic)[0].qos_profile
            assert offered.reliability.name.lower() == recorded_qos[topic]["reliability"], topic
            assert offered.durability.name.lower() == recorded_qos[topic]["durability"], topic
        spin_until(executor, lambda: player.poll() is not None and len(received) >= len(expected), 120)
    finally:
        if player.poll() is None:
            player.kill()
        out, err = player.communicate(timeout=30)
    assert player.returncode == 0, out + err
    assert f"published {len(expected)} messages" in out

    by_topic_expected: dict[str, list] = {}
    for topic, data in expected:
        by_topic_expected.setdefault(topic, []).append(data)
    by_topic_received: dict[str, list] = {}
    for _, topic, data in received:
        by_topic_received.setdefault(topic, []).append(data)
    for topic, messages in by_topic_expected.items():
        got = by_topic_received.get(topic, [])
        assert len(got) == len(messages), f"{topic}: {len(got)} received, {len(messages)} in the bag"
        assert all(same_payload(g, e) for g, e in zip(got, messages)), f"{topic}: payloads differ or are out of order"
    # across topics: the player's send times follow the bag's log-time order
    in_send_order = [(topic, data) for _, topic, data in sorted(received, key=lambda r: r[0])]
    assert all(t == e[0] and same_payload(d, e[1]) for (t, d), e in zip(in_send_order, expected))


@pytest.mark.ros
@pytest.mark.processes
def test_replay_of_chosen_topics(run_folder, ros_context, executor, domain_id):
    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    node = Node("replay_probe", context=ros_context)
    executor.add_node(node)
    offers = recorded_offers(run_folder / "bag")
    got = []
    node.create_subscription(Odometry, "/follower_2/odom", got.append, reader_qos(offers["/follower_2/odom"]))
    others = []
    node.create_subscription(Odometry, "/leader/odom", others.append, reader_qos(offers["/leader/odom"]))
    player = subprocess.Popen(
        [
            str(REPO_ROOT / "scripts" / "cmas"),
            "replay",
            str(run_folder / "bag"),
            "--rate",
            "4",
            "--topics",
            "/follower_2/odom",
            "--domain-id",
            str(domain_id),
            "--wait-for-subscribers",
            "30",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        spin_until(executor, lambda: player.poll() is not None and len(got) >= 251, 60)
    finally:
        if player.poll() is None:
            player.kill()
        player.communicate(timeout=30)
    assert player.returncode == 0
    assert [round(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, 3) for m in got] == [
        round(0.02 * k, 3) for k in range(251)
    ]
    assert others == [], "only the chosen topics are republished"


@pytest.mark.ros
@pytest.mark.processes
def test_replay_loop_starts_again_at_the_end_until_ctrl_c(run_folder, ros_context, executor, domain_id):
    """``--loop`` plays the bag again from its start after the last message, until Ctrl-C (exit 130)."""
    import signal

    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    node = Node("replay_loop_probe", context=ros_context)
    executor.add_node(node)
    got = []
    node.create_subscription(
        Odometry, "/follower_2/odom", got.append, reader_qos(recorded_offers(run_folder / "bag")["/follower_2/odom"])
    )
    player = subprocess.Popen(
        [
            str(REPO_ROOT / "scripts" / "cmas"),
            "replay",
            str(run_folder / "bag"),
            "--rate",
            "4",
            "--topics",
            "/follower_2/odom",
            "--loop",
            "--domain-id",
            str(domain_id),
            "--wait-for-subscribers",
            "30",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert spin_until(executor, lambda: len(got) >= 251 + 20, 90), f"{len(got)} messages, player: {player.poll()}"
        assert player.poll() is None, "a looping replay keeps going after the last message"
        player.send_signal(signal.SIGINT)
        _, err = player.communicate(timeout=30)
    finally:
        if player.poll() is None:
            player.kill()
            player.communicate(timeout=30)
    assert player.returncode == 130, err
    assert "interrupted after" in err
    stamps = [round(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, 3) for m in got]
    one_pass = [round(0.02 * k, 3) for k in range(251)]
    assert stamps[:251] == one_pass and stamps[251:271] == one_pass[:20], "the second pass starts again at t = 0"


# -- the controller check -----------------------------------------------------------------------
@pytest.mark.ros
@pytest.mark.processes
def test_check_controller_reproduces_every_command(run_folder, tmp_path):
    report = tmp_path / "check.json"
    result = cmas("replay", run_folder / "bag", "--check-controller", "--json", report)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "PASS" in result.stdout
    data = json.loads(report.read_text())
    assert data["passed"] and [r["robot"] for r in data["robots"]] == ROBOTS
    for r in data["robots"]:
        assert r["compared"] == 251, r
        assert r["max_abs_dv"] == 0.0 and r["max_abs_domega"] == 0.0, r  # bit for bit, not only within 1e-9


@pytest.mark.ros
@pytest.mark.processes
def test_check_controller_catches_a_changed_gain(run_folder, tmp_path):
    report = tmp_path / "check.json"
    result = cmas(
        "replay", run_folder / "bag", "--check-controller", "--gains", GAINS / "bounded.json", "--json", report
    )
    assert result.returncode == 2, result.stdout + result.stderr
    assert "FAIL" in result.stdout and "DIFFERS" in result.stdout
    robots = {r["robot"]: r for r in json.loads(report.read_text())["robots"]}
    assert max(robots["leader"]["max_abs_dv"], robots["leader"]["max_abs_domega"]) > 1e-3
    assert robots["leader"]["first_difference_t"] == 0.0
    for fid in ROBOTS[1:]:  # the followers hear the recorded leader: they are unchanged
        assert robots[fid]["max_abs_dv"] == 0.0 and robots[fid]["max_abs_domega"] == 0.0


@pytest.mark.ros
def test_check_controller_catches_one_gain_changed_slightly(run_folder):
    """One entry of one vertex gain moved by 1e-6: the check sees it (no DDS, in process)."""
    from cmas_leader.convex_law import ConvexController
    from cmas_leader.gainfile import GainSet, load_gains
    from cmas_tools.analysis.replay_check import check_controllers
    from cmas_tools.bag.reader import open_bag

    bag = open_bag(run_folder / "bag")
    recorded = load_gains(run_folder / "bag" / "run" / "gains.json")
    F = np.array(recorded.F)
    F[:, 1, 1] += 1e-6  # every vertex: the blend sees the change wherever zeta is
    changed = ConvexController(GainSet(recorded.formulation, recorded.names, recorded.bounds, F, recorded.certified))
    report = check_controllers(bag, leader_override=changed)
    leader = report.robots[0]
    assert not report.passed and leader.robot == "leader"
    assert 0 < leader.max_domega < 1e-3, "a tiny change gives a tiny, but visible, difference"
    unchanged = check_controllers(bag)
    assert unchanged.passed and unchanged.robots[0].max_domega == 0.0


@pytest.mark.ros
@pytest.mark.processes
def test_bad_input_is_refused_in_one_line(run_folder, tmp_path, capsys):
    """The first through ``scripts/cmas``, the others through ``main`` in this process."""
    from cmas_tools.commands.replay import main

    missing = tmp_path / "missing"
    assert_one_clear_error(cmas("replay", missing), "replay", "does not exist")
    replay = lambda *argv: in_process(capsys, main, *argv)  # noqa: E731
    assert_one_clear_error(replay(missing, "--check-controller"), "replay", "does not exist")
    not_mcap = tmp_path / "bag.mcap"
    not_mcap.write_bytes(b"\x00" * 100)
    assert_one_clear_error(replay(not_mcap), "replay", "not an MCAP file")
    cut = truncated_copy(run_folder / "bag", tmp_path / "cut.mcap")
    line = assert_one_clear_error(replay(cut, "--check-controller"), "replay", "truncated", "--allow-truncated")
    assert f"of {cut.stat().st_size} bytes" in line
    assert_one_clear_error(replay(run_folder / "bag", "--topics", "/nope"), "replay", "/nope")
    assert_one_clear_error(replay(run_folder / "bag", "--rate", "0"), "replay", "--rate")

    # a bag with its run description but without the command topics
    stripped = copy_topics(run_folder / "bag", tmp_path / "stripped", {"/clock", "/leader/odom", "/leader/state"})
    shutil.copytree(run_folder / "bag" / "run", stripped / "run")
    assert_one_clear_error(replay(stripped, "--check-controller"), "replay", "/leader/cmd_vel")
    # a bare .mcap has no run description: the check says what it needs
    (mcap_file,) = (run_folder / "bag").glob("*.mcap")
    bare = tmp_path / "bare.mcap"
    shutil.copyfile(mcap_file, bare)
    assert_one_clear_error(replay(bare, "--check-controller"), "replay", "run/params.yaml")


# -- the visualisation node -------------------------------------------------------------------
@pytest.mark.ros
def test_viz_node_draws_paths_robots_reference_and_graph(ros_context, executor):
    from nav_msgs.msg import Path as PathMsg
    from rclpy.node import Node
    from visualization_msgs.msg import MarkerArray

    from cmas_common.conversions import time_msg
    from cmas_common.qos import DATA_QOS
    from cmas_msgs.msg import AgentState, TrackingError
    from cmas_sim.viz_node import VizNode
    from cmas_tools.launch.parameters import as_parameter_overrides, viz_parameters
    from cmas_tools.scenario import load_scenario

    paper = load_scenario(PAPER)
    values = viz_parameters(paper)  # as cmas run and cmas replay give them
    assert values["robots"] == ROBOTS and sorted(values["edges"]) == sorted(
        [
            "leader>follower_1",
            "leader>follower_2",
            "follower_1>follower_3",
            "follower_1>follower_4",
            "follower_2>follower_5",
        ]
    )
    viz = VizNode(context=ros_context, parameter_overrides=as_parameter_overrides(values))
    probe = Node("viz_probe", context=ros_context)
    for n in (viz, probe):
        executor.add_node(n)
    states = {r: probe.create_publisher(AgentState, f"/{r}/state", DATA_QOS) for r in ROBOTS}
    errors = probe.create_publisher(TrackingError, "/leader/tracking_error", DATA_QOS)
    markers, paths = [], []
    probe.create_subscription(MarkerArray, "/cmas/markers", markers.append, DATA_QOS)
    probe.create_subscription(PathMsg, "/follower_3/path", paths.append, DATA_QOS)
    assert spin_until(executor, lambda: all(p.get_subscription_count() for p in states.values()), 10)
    for k in range(5):
        for i, r in enumerate(ROBOTS):
            s = AgentState()
            s.header.stamp = time_msg(0.02 * k)
            s.x, s.y, s.heading, s.healthy, s.status = float(i) + 0.1 * k, 0.0, 0.5, True, "ok"
            states[r].publish(s)
        e = TrackingError()
        e.header.stamp = time_msg(0.02 * k)
        e.x_ref, e.y_ref = 2.0, 0.1 * k
        errors.publish(e)
        executor.spin_once(timeout_sec=0.01)
    assert spin_until(executor, lambda: paths and len(paths[-1].poses) == 5 and markers, 10)
    kinds = {(m.ns, m.id) for m in markers[-1].markers}
    assert {("robots", k) for k in range(6)} <= kinds and ("reference", 0) in kinds and ("reference", 1) in kinds
    assert len([m for m in markers[-1].markers if m.ns == "graph"]) == 5
    assert paths[-1].header.frame_id == "world"
    assert [round(p.pose.position.x, 6) for p in paths[-1].poses] == [round(3.0 + 0.1 * k, 6) for k in range(5)]
