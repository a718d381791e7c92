"""Recording to rosbag2-style MCAP bags and reading them back.

(a) the recorder node in-process records every message of several types, read back with rosbags
and with mcap/mcap_ros2; (b) the recorder as a process finalizes its bag on SIGINT and SIGTERM;
(c) bag_reader's errors (missing path, not MCAP, truncated, missing topics) and a killed writer's
file; (d) the schema text of nav_msgs/msg/Odometry; plus the writer's own contract.
"""

from __future__ import annotations

import gc
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from support import spin_until

from cmas_tools.bag.msg_definitions import DefinitionNotFound, full_definition, type_hash
from cmas_tools.bag.reader import (
    BagError,
    channel_qos,
    open_bag,
    read_messages,
    require_topics,
    topic_counts,
    topic_types,
)
from cmas_tools.bag.writer import BagWriter, offered_qos_yaml

INFINITE = {"sec": 9223372036, "nsec": 854775807}
RELIABLE_QOS = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": INFINITE,
    "lifespan": INFINITE,
    "liveliness": "automatic",
    "liveliness_lease_duration": INFINITE,
    "avoid_ros_namespace_conventions": False,
}


# -- message factories shared by the tests ----------------------------------------------------


def make_string(k):
    from std_msgs.msg import String

    return String(data=f"message {k}")


def make_odometry(k):
    from nav_msgs.msg import Odometry

    msg = Odometry()
    msg.header.frame_id = "world"
    msg.header.stamp.sec = k
    msg.child_frame_id = "robot_0/base_link"
    msg.pose.pose.position.x = 0.5 * k
    msg.pose.pose.position.y = -0.25 * k
    msg.twist.twist.angular.z = 0.01 * k
    return msg


def make_agent_state(k):
    from cmas_msgs.msg import AgentState

    return AgentState(
        agent_id="robot_0",
        agent_index=3,
        x=1.0 + k,
        y=2.0 - k,
        heading=0.1 * k,
        speed=0.2,
        consensus_speed=0.2,
        healthy=k % 2 == 0,
        status="ok",
    )


def make_clock(k):
    from rosgraph_msgs.msg import Clock

    msg = Clock()
    msg.clock.sec = 100 + k
    msg.clock.nanosec = 5_000_000 * k
    return msg


def message_fields(msg) -> tuple:
    """The fields these tests vary, read the same way from rclpy, rosbags and mcap_ros2 objects."""
    name = type(msg).__name__
    if "String" in name:
        return (msg.data,)
    if "Odometry" in name:
        return (
            msg.header.frame_id,
            msg.header.stamp.sec,
            msg.child_frame_id,
            msg.pose.pose.position.x,
            msg.pose.pose.position.y,
            msg.twist.twist.angular.z,
        )
    if "AgentState" in name:
        return (msg.agent_id, msg.agent_index, msg.x, msg.y, msg.heading, bool(msg.healthy), msg.status)
    if "Clock" in name:
        return (msg.clock.sec, msg.clock.nanosec)
    raise AssertionError(f"unexpected message class {name}")


# -- (a) in-process recording ------------------------------------------------------------------


@pytest.mark.ros
def test_recorder_in_process_records_every_message_readable_by_rosbags_and_mcap(ros_context, executor, tmp_path):
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from cmas_msgs.msg import AgentState
    from cmas_tools.bag.recorder_node import RecorderNode

    n = 40
    topics = {
        "/chatter": ("std_msgs/msg/String", String, make_string),
        "/robot_0/odom": ("nav_msgs/msg/Odometry", Odometry, make_odometry),
        "/robot_0/state": ("cmas_msgs/msg/AgentState", AgentState, make_agent_state),
        "/clock": ("rosgraph_msgs/msg/Clock", Clock, make_clock),
    }
    talker = rclpy.create_node("talker", context=ros_context)
    publishers = {topic: talker.create_publisher(cls, topic, n) for topic, (_, cls, _) in topics.items()}
    latched = talker.create_publisher(
        String, "/latched", QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    )
    latched.publish(String(data="published before the recorder started"))
    executor.add_node(talker)

    bag_dir, stats_file = tmp_path / "bag", tmp_path / "stats" / "recorder.json"
    stats_file.parent.mkdir()
    recorder = RecorderNode(
        context=ros_context,
        parameter_overrides=[Parameter("output", value=str(bag_dir)), Parameter("stats_file", value=str(stats_file))],
    )
    executor.add_node(recorder)
    wanted = set(topics) | {"/latched"}
    assert spin_until(
        executor,
        lambda: (
            wanted <= set(recorder.recorded_topics)
            and all(p.get_subscription_count() >= 1 for p in publishers.values())
        ),
        timeout=20,
    ), f"recorder subscribed to {recorder.recorded_topics} only"
    assert spin_until(executor, lambda: recorder.counts.get("/latched") == 1, timeout=10)

    sent = {topic: [] for topic in topics}
    for k in range(n):
        for topic, (_, _, make) in topics.items():
            msg = make(k)
            publishers[topic].publish(msg)
            sent[topic].append(msg)
        executor.spin_once(timeout_sec=0)
    assert spin_until(executor, lambda: all(recorder.counts[t] == n for t in topics), timeout=20), recorder.counts
    recorder.close()
    recorder.close()  # idempotent

    # Our own reader: counts, types, QoS, payloads as sent (CDR padding bytes are not deterministic,
    # so the raw bytes are compared by length and the content decoded).
    bag = open_bag(bag_dir)
    assert bag.truncation is None
    counts = topic_counts(bag)
    assert {t: counts[t] for t in topics} == {t: n for t in topics}
    assert counts["/latched"] == 1
    assert "/parameter_events" not in counts  # excluded by default
    assert "/rosout" in counts  # recorded by default
    assert {t: topic_types(bag)[t] for t in topics} == {t: spec[0] for t, spec in topics.items()}
    assert channel_qos(bag, "/latched")[0]["durability"] == "transient_local"
    assert channel_qos(bag, "/chatter")[0]["reliability"] == "reliable"
    for topic in topics:
        raw = [m.message for m in read_messages(bag, [topic], decode=False)]
        assert [len(r) for r in raw] == [len(serialize_message(m)) for m in sent[topic]], topic
        decoded = [message_fields(m.message) for m in read_messages(bag, [topic])]
        assert decoded == [message_fields(m) for m in sent[topic]], topic
    stamps = [(m.log_time_ns, m.publish_time_ns) for m in read_messages(bag, decode=False)]
    assert [log for log, _ in stamps] == sorted(log for log, _ in stamps)  # log-time order
    assert all(0 < sent_at <= received for received, sent_at in stamps)  # publish (send) time precedes log time
    assert json.loads(stats_file.read_text()) == counts

    # metadata.yaml (rosbag2 version 9) lists every topic with its count.
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["bag_0.mcap"]
    listed = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in listed.items()} == counts
    assert listed["/robot_0/odom"]["topic_metadata"]["type"] == "nav_msgs/msg/Odometry"
    assert listed["/chatter"]["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert info["message_count"] == sum(counts.values())

    # rosbags, an independent reader, on the bag folder.
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    typestore.register(
        get_types_from_msg(
            (
                Path(os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)[0]) / "share/cmas_msgs/msg/AgentState.msg"
            ).read_text(),
            "cmas_msgs/msg/AgentState",
        )
    )
    with AnyReader([bag_dir], default_typestore=typestore) as reader:
        connections = {c.topic: c for c in reader.connections}
        assert {t: connections[t].msgtype for t in topics} == {t: spec[0] for t, spec in topics.items()}
        assert {t: connections[t].msgcount for t in topics} == {t: n for t in topics}
        got = {t: [] for t in topics}
        for connection, _, data in reader.messages(connections=[connections[t] for t in topics]):
            got[connection.topic].append(message_fields(reader.deserialize(data, connection.msgtype)))
    assert got == {t: [message_fields(m) for m in sent[t]] for t in topics}

    # mcap with the mcap_ros2 decoder: schemas, channel metadata, payloads.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(bag.path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        for topic, (type_name, _, _) in topics.items():
            channel = channels[topic]
            schema = summary.schemas[channel.schema_id]
            assert (schema.name, schema.encoding, channel.message_encoding) == (type_name, "ros2msg", "cdr")
            assert schema.data.decode() == full_definition(type_name)
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["reliability"] == "reliable"
            assert channel.metadata["topic_type_hash"] == type_hash(type_name)
        got = {t: [] for t in topics}
        for _, channel, _, decoded in reader.iter_decoded_messages(topics=list(topics)):
            got[channel.topic].append(message_fields(decoded))
        assert got == {t: [message_fields(m) for m in sent[t]] for t in topics}
        records = {m.name: m.metadata for m in reader.iter_metadata()}
    assert yaml.safe_load(records["rosbag2"]["serialized_metadata"]) == info


@pytest.mark.ros
def test_recorder_refuses_a_used_output_folder(ros_context, tmp_path):
    from rclpy.parameter import Parameter

    from cmas_tools.bag.recorder_node import RecorderNode

    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "old_0.mcap").write_bytes(b"an earlier run")
    with pytest.raises(FileExistsError, match="not empty"):
        RecorderNode(context=ros_context, parameter_overrides=[Parameter("output", value=str(tmp_path / "bag"))])
    assert [p.name for p in (tmp_path / "bag").iterdir()] == ["old_0.mcap"]


# -- (b) the recorder as a process, stopped by a signal ------------------------------------------


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_recorder_process_finalizes_bag_on_signal(ros_context, executor, tmp_path, stop_signal):
    import rclpy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    bag_dir, stats_file, log = tmp_path / "bag", tmp_path / "recorder.json", tmp_path / "recorder.log"
    talker = rclpy.create_node("talker", context=ros_context)
    chatter = talker.create_publisher(String, "/chatter", 100)
    clock = talker.create_publisher(Clock, "/clock", 100)
    executor.add_node(talker)
    command = [
        sys.executable,
        "-m",
        "cmas_tools.bag.recorder_node",
        "--ros-args",
        "-p",
        f"output:={bag_dir}",
        "-p",
        "topics:=[/chatter, /clock]",
        "-p",
        f"stats_file:={stats_file}",
    ]
    with open(log, "w") as out:
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ))
    try:
        assert spin_until(
            executor, lambda: chatter.get_subscription_count() >= 1 and clock.get_subscription_count() >= 1, timeout=30
        ), log.read_text()
        for k in range(30):
            chatter.publish(make_string(k))
            clock.publish(make_clock(k))
            executor.spin_once(timeout_sec=0.01)
        spin_until(executor, lambda: False, timeout=1.0)  # let the last messages arrive
        process.send_signal(stop_signal)
        assert process.wait(timeout=30) == 0, log.read_text()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()

    bag = open_bag(bag_dir)  # strict: a finalized file with its summary
    assert bag.truncation is None and bag.metadata["version"] == 9
    counts = topic_counts(bag)
    assert set(counts) == {"/chatter", "/clock"}
    assert json.loads(stats_file.read_text()) == counts
    texts = [m.message.data for m in read_messages(bag, ["/chatter"])]
    assert texts, "no /chatter message recorded"
    first = int(texts[0].split()[-1])
    assert texts == [f"message {k}" for k in range(first, first + len(texts))]  # none lost in between
    seconds = [m.message.clock.sec for m in read_messages(bag, ["/clock"])]
    assert seconds == list(range(seconds[0], seconds[0] + len(seconds)))

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts


# -- (c) reader errors and a killed writer --------------------------------------------------------


def write_sample_bag(folder: Path, n: int = 400, **writer_options) -> dict[str, list]:
    """A bag of n Odometry and 2n Clock messages, as the recorder would write them; returns what was sent."""
    from rclpy.serialization import serialize_message

    sent = {"/robot_0/odom": [], "/clock": []}
    with BagWriter(folder, **writer_options) as writer:
        writer.add_topic(
            "/robot_0/odom",
            "nav_msgs/msg/Odometry",
            offered_qos_yaml([RELIABLE_QOS]),
            type_hash("nav_msgs/msg/Odometry"),
        )
        writer.add_topic(
            "/clock", "rosgraph_msgs/msg/Clock", offered_qos_yaml([RELIABLE_QOS]), type_hash("rosgraph_msgs/msg/Clock")
        )
        t = 1_700_000_000_000_000_000
        for _ in range(n):
            for topic, make in (("/clock", make_clock), ("/robot_0/odom", make_odometry), ("/clock", make_clock)):
                t += 1_000_000
                msg = make(len(sent[topic]))
                writer.write(topic, serialize_message(msg), t, t - 500)
                sent[topic].append(msg)
    return sent


def test_open_bag_missing_path_is_a_clear_error(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        open_bag(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no .mcap file"):
        open_bag(tmp_path / "empty")


def test_open_bag_refuses_a_text_file_named_mcap(tmp_path):
    fake = tmp_path / "notes.mcap"
    fake.write_text("this is not a bag\n")
    with pytest.raises(BagError, match=r"notes\.mcap is not an MCAP file"):
        open_bag(fake)


def test_truncated_bag_reports_how_much_was_read(tmp_path):
    sent = write_sample_bag(tmp_path / "bag", chunk_size=4096)
    whole = (tmp_path / "bag" / "bag_0.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) // 2])

    with pytest.raises(BagError) as raised:
        open_bag(cut)
    text = str(raised.value)
    partial = open_bag(cut, allow_truncated=True)
    readable = partial.truncation
    assert "truncated" in text and f"read {readable.bytes_read} of {len(whole) // 2} bytes" in text
    assert f"{readable.message_count} messages" in text and "/robot_0/odom" in text and "/clock" in text
    total = sum(len(v) for v in sent.values())
    assert 0.3 * total < readable.message_count < 0.6 * total  # about half of a file cut in half
    assert readable.bytes_read <= len(whole) // 2
    assert topic_counts(partial) == readable.topic_counts
    for topic in sent:  # what could be read is the first part of what was written, in order
        got = [message_fields(m.message) for m in read_messages(partial, [topic])]
        assert got == [message_fields(m) for m in sent[topic][: len(got)]]


def test_killed_writer_leaves_every_flushed_message_readable(tmp_path):
    """What a SIGKILLed recorder leaves: the flushed chunks, without summary or metadata.yaml."""
    from rclpy.serialization import serialize_message

    writer = BagWriter(tmp_path / "run", flush_interval_s=3600)
    writer.add_topic("/chatter", "std_msgs/msg/String", offered_qos_yaml([RELIABLE_QOS]), "RIHS01_00")
    for k in range(100):
        writer.write("/chatter", serialize_message(make_string(k)), 1000 + k, 1000 + k)
    writer.flush()
    for k in range(100, 105):  # still in the chunk being built when the process dies
        writer.write("/chatter", serialize_message(make_string(k)), 1000 + k, 1000 + k)
    killed = tmp_path / "killed"
    killed.mkdir()
    shutil.copy(writer.mcap_path, killed / "killed_0.mcap")
    writer.close()

    with pytest.raises(BagError, match="100 messages"):
        open_bag(killed)
    bag = open_bag(killed, allow_truncated=True)
    assert [m.message.data for m in read_messages(bag)] == [f"message {k}" for k in range(100)]


def test_writer_finishes_a_chunk_every_flush_interval_and_keeps_send_time_apart(tmp_path, monkeypatch):
    """A kill loses at most the last flush_interval_s; publish_time (send), log_time (receive), sequence kept."""
    from types import SimpleNamespace

    from mcap.reader import make_reader
    from rclpy.serialization import serialize_message

    import cmas_tools.bag.writer as writer_module

    now = [0.0]
    monkeypatch.setattr(writer_module, "time", SimpleNamespace(monotonic=lambda: now[0]))
    writer = BagWriter(tmp_path / "run", flush_interval_s=1.0)
    writer.add_topic("/chatter", "std_msgs/msg/String", offered_qos_yaml([RELIABLE_QOS]), "RIHS01_00")
    for k in range(30):  # 0.1 s apart: chunks are finished by the writes at 1.0 s (k = 10) and 2.0 s (k = 20)
        now[0] = k / 10
        writer.write("/chatter", serialize_message(make_string(k)), 5000 + k, 4000 + k, sequence=k)
    killed = tmp_path / "killed"
    killed.mkdir()
    shutil.copy(writer.mcap_path, killed / "killed_0.mcap")
    writer.close()

    salvaged = list(read_messages(open_bag(killed, allow_truncated=True)))
    assert [m.message.data for m in salvaged] == [f"message {k}" for k in range(21)]
    assert [(m.log_time_ns, m.publish_time_ns) for m in salvaged] == [(5000 + k, 4000 + k) for k in range(21)]
    with open(writer.mcap_path, "rb") as stream:
        stored = [(m.log_time, m.publish_time, m.sequence) for _, _, m in make_reader(stream).iter_messages()]
    assert stored == [(5000 + k, 4000 + k, k) for k in range(30)]


def test_require_topics_names_the_missing_topics(tmp_path):
    write_sample_bag(tmp_path / "bag", n=5)
    bag = open_bag(tmp_path / "bag")
    require_topics(bag, ["/clock", "/robot_0/odom"])
    with pytest.raises(BagError, match=r"lacks topic\(s\) /robot_3/odom, /leader/tracking_error") as raised:
        require_topics(bag, ["/clock", "/robot_3/odom", "/leader/tracking_error"])
    assert "it has: /clock, /robot_0/odom" in str(raised.value)
    with pytest.raises(BagError, match="/robot_3/odom"):
        list(read_messages(bag, ["/robot_3/odom"]))


def test_reader_works_on_folder_and_bare_file_alike(tmp_path):
    sent = write_sample_bag(tmp_path / "bag", n=50)
    folder, bare = open_bag(tmp_path / "bag"), open_bag(tmp_path / "bag" / "bag_0.mcap")
    assert folder.folder == tmp_path / "bag" and bare.folder is None
    assert topic_counts(folder) == topic_counts(bare) == {t: len(v) for t, v in sent.items()}
    assert folder.metadata == bare.metadata  # from the MCAP 'rosbag2' record
    assert bare.duration_ns == 149 * 1_000_000


# -- the writer's contract -------------------------------------------------------------------


def test_writer_refuses_a_non_empty_folder_and_bad_use(tmp_path):
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "something").write_text("x")
    with pytest.raises(FileExistsError, match="not empty"):
        BagWriter(tmp_path / "used")
    writer = BagWriter(tmp_path / "bag")
    writer.add_topic("/a", "std_msgs/msg/String", "[]", "RIHS01_00")
    writer.add_topic("/a", "std_msgs/msg/String", "[]", "RIHS01_00")  # the same again: a no-op
    with pytest.raises(ValueError, match="already in the bag as std_msgs/msg/String"):
        writer.add_topic("/a", "nav_msgs/msg/Odometry", "[]", "RIHS01_00")
    with pytest.raises(KeyError, match="/b was not added"):
        writer.write("/b", b"", 0, 0)
    with pytest.raises(DefinitionNotFound, match="AMENT_PREFIX_PATH"):
        writer.add_topic("/c", "no_such_msgs/msg/Thing", "[]", "RIHS01_00")
    writer.close()
    writer.close()
    with pytest.raises(RuntimeError, match="closed"):
        writer.write("/a", b"", 0, 0)
    assert topic_counts(open_bag(tmp_path / "bag")) == {"/a": 0}


def test_offered_qos_yaml_is_rosbag2s_layout():
    text = offered_qos_yaml([RELIABLE_QOS])
    assert text.startswith("- history: keep_last\n  depth: 10\n  reliability: reliable\n")
    assert "&" not in text and "*" not in text  # no YAML anchors
    assert yaml.safe_load(text) == [RELIABLE_QOS]
    assert offered_qos_yaml([]) == "[]"
    with pytest.raises(ValueError, match="lacks lifespan"):
        offered_qos_yaml([{k: v for k, v in RELIABLE_QOS.items() if k != "lifespan"}])


# -- (d) message definitions ----------------------------------------------------------------------


def test_odometry_full_definition_lists_each_dependency_once():
    text = full_definition("nav_msgs/msg/Odometry")
    own = Path(os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)[0], "share/nav_msgs/msg/Odometry.msg")
    assert text.startswith(own.read_text())
    dependencies = [
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]
    lines = text.splitlines()
    assert [line[5:] for line in lines if line.startswith("MSG: ")] == dependencies  # depth-first, sorted
    for index, line in enumerate(lines):
        if line.startswith("MSG: "):
            assert lines[index - 1] == "=" * 80
    assert sum(1 for line in lines if set(line) == {"="}) == len(dependencies)


def test_shared_dependencies_appear_once_where_first_reached():
    """nav_msgs/Path reaches std_msgs/Header twice (itself and through PoseStamped): one section."""
    lines = full_definition("nav_msgs/msg/Path").splitlines()
    assert [line[5:] for line in lines if line.startswith("MSG: ")] == [
        "geometry_msgs/PoseStamped",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]
    sections = [
        line for line in full_definition("visualization_msgs/msg/MarkerArray").splitlines() if line.startswith("MSG: ")
    ]
    assert len(sections) == len(set(sections)) and "MSG: std_msgs/Header" in sections


def test_full_definition_decodes_a_real_message():
    """The schema text is enough for mcap_ros2 to decode the CDR bytes rclpy produced."""
    from mcap_ros2._dynamic import generate_dynamic
    from rclpy.serialization import serialize_message

    decoders = generate_dynamic("nav_msgs/msg/Odometry", full_definition("nav_msgs/msg/Odometry"))
    decoded = decoders["nav_msgs/msg/Odometry"](serialize_message(make_odometry(7)))
    assert message_fields(decoded) == message_fields(make_odometry(7))


def test_missing_definition_is_a_clear_error(monkeypatch):
    from cmas_tools.bag.msg_definitions import msg_text

    with pytest.raises(DefinitionNotFound, match="no_such_msgs.*AMENT_PREFIX_PATH"):
        full_definition("no_such_msgs/msg/Thing")
    with pytest.raises(DefinitionNotFound, match=r"std_msgs/msg/NoSuchType\.msg"):
        full_definition("std_msgs/msg/NoSuchType")
    monkeypatch.delenv("AMENT_PREFIX_PATH")
    full_definition.cache_clear()  # errors are not cached; earlier successes are
    msg_text.cache_clear()
    with pytest.raises(DefinitionNotFound, match="AMENT_PREFIX_PATH"):
        full_definition("std_msgs/msg/Diagnostic")


def test_a_sample_delivered_twice_is_recorded_once():
    """A transient-local writer replays its history to a reader that matches again."""
    from cmas_tools.bag.recorder_node import _TopicCallback

    class Writer:
        closed = False

        def __init__(self):
            self.written = []

        def write(self, topic, data, log_time, publish_time, sequence=0):
            self.written.append((topic, data, publish_time, sequence))

    writer = Writer()
    callback = _TopicCallback("/t", writer)
    first = {"source_timestamp": 100, "received_timestamp": 101, "publication_sequence_number": 1}
    second = {"source_timestamp": 200, "received_timestamp": 201, "publication_sequence_number": 2}
    for info in (first, second, dict(first, received_timestamp=500), dict(second, received_timestamp=501)):
        callback(b"x", info)
    callback((b"x", {"source_timestamp": 300, "received_timestamp": 301, "publication_sequence_number": 3}))
    assert [w[3] for w in writer.written] == [1, 2, 3] and callback.duplicates == 2
    # the memory holds the last REMEMBERED pairs, out of the garbage collector's walk
    n = callback.REMEMBERED
    for k in range(4, n + 4):
        callback(b"x", {"source_timestamp": 100 * k, "received_timestamp": 1, "publication_sequence_number": k})
    assert len(callback.seen) == n and not gc.is_tracked(callback.seen)
    callback(b"x", second)  # forgotten: the oldest three went
    callback(b"x", {"source_timestamp": 100 * n, "received_timestamp": 1, "publication_sequence_number": n})
    assert [w[3] for w in writer.written[-2:]] == [3 + n, 2] and callback.duplicates == 3
