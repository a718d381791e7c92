"""``cmas bag reindex``: a bag folder left by a SIGKILLed writer or recorder made complete again.

Ground truth for "every message that reached the disk" is read independently with the ``mcap``
library: the messages of the killed file's complete chunks. The result is read back with
``rosbags`` and ``mcap`` (independent readers), with ``metadata.yaml``, with our reader and by
``cmas report``.
"""

from __future__ import annotations

import hashlib
import os
import signal
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import rclpy
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String
from support import REPO_ROOT, spin_until

import cmas_tools.bag.reindex as reindex
from cmas_tools.bag.msg_definitions import full_definition, type_hash
from cmas_tools.bag.reader import BagError, message_class, open_bag, read_messages, topic_counts
from cmas_tools.bag.writer import MESSAGE_RECORD_OVERHEAD, BagWriter, offered_qos_yaml
from cmas_tools.commands.bag import main as bag_main
from cmas_tools.commands.report import main as report_main
from team_bag import QOS, TOPICS, message_times, step_messages, write_steps

TEAM_BAG_SCRIPT = Path(__file__).with_name("team_bag.py")


def complete_chunk_messages(mcap_file: Path) -> dict[str, list[tuple[int, int, int, bytes]]]:
    """Per topic, the (log, publish, sequence, data) of every message in a complete chunk of the
    file (CRC-checked), read with the mcap library alone; what follows the last one is ignored."""
    channels: dict[int, str] = {}
    found: dict[str, list] = {}
    with open(mcap_file, "rb") as stream:
        records = StreamReader(stream, emit_chunks=True, validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except (McapError, struct.error, UnicodeDecodeError, ValueError):  # the file ends inside a record
                break
            if not isinstance(record, Chunk):
                continue
            for inner in breakup_chunk(record, validate_crc=True):
                if isinstance(inner, Channel):
                    channels[inner.id] = inner.topic
                    found.setdefault(inner.topic, [])
                elif isinstance(inner, Message):
                    found[channels[inner.channel_id]].append(
                        (inner.log_time, inner.publish_time, inner.sequence, inner.data)
                    )
    return found


def stored_messages(mcap_file: Path) -> dict[str, list[tuple[int, int, int, bytes]]]:
    """Per topic, the (log, publish, sequence, data) of a finished file, through its indexes (mcap)."""
    out: dict[str, list] = {}
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream)
        for channel in reader.get_summary().channels.values():
            out[channel.topic] = []
        for _, channel, message in reader.iter_messages(log_time_order=True):
            out[channel.topic].append((message.log_time, message.publish_time, message.sequence, message.data))
    return out


def rosbags_counts_and_types(folder: Path) -> tuple[dict[str, int], dict[str, str], dict[str, list]]:
    """Counts, types and decoded messages per topic of a bag folder, read by rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = REPO_ROOT / "ros2_ws" / "src" / "cmas_msgs" / "msg"
    for name in ("AgentState", "TrackingError"):
        typestore.register(get_types_from_msg((msg_dir / f"{name}.msg").read_text(), f"cmas_msgs/msg/{name}"))
    decoded: dict[str, list] = {}
    with AnyReader([folder], default_typestore=typestore) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, _, raw in reader.messages():
            decoded.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return counts, types, decoded


def metadata_counts(folder: Path) -> dict[str, int]:
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {e["topic_metadata"]["name"]: e["message_count"] for e in info["topics_with_message_count"]}
    assert info["message_count"] == sum(counts.values())
    assert info["relative_file_paths"] == [f"{folder.name}_0.mcap"]
    return counts


def folder_digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def sent_by_topic(steps: int) -> dict[str, list[tuple[int, int, int, object]]]:
    """Per topic, the (log, publish, sequence, message) the team writer wrote in ``steps`` steps."""
    out: dict[str, list] = {topic: [] for topic in TOPICS}
    for k in range(steps):
        for i, (topic, message) in enumerate(step_messages(k)):
            out[topic].append((*message_times(k, i), message))
    return out


def decoded(topic: str, records: list[tuple[int, int, int, bytes]]) -> list[tuple[int, int, int, object]]:
    """``records`` with their CDR bytes decoded (the bytes themselves hold unset padding)."""
    cls = message_class(TOPICS[topic])
    return [(log, publish, sequence, deserialize_message(data, cls)) for log, publish, sequence, data in records]


def full_disk(*args, **kwargs):
    raise OSError(28, "No space left on device")


# -- a BagWriter process killed mid-recording ---------------------------------------------------

STEPS = 500
#: small chunks, below the 8 KiB buffer of Python's file objects: a finished chunk left in that
#: buffer (not handed to the operating system) is lost with the process, on top of the chunk in progress
CHUNK_BYTES = 3000


@pytest.fixture(scope="module")
def killed_team_bag(tmp_path_factory) -> tuple[Path, bytes]:
    """A team bag whose writer was SIGKILLed after STEPS steps, its last chunk unfinished; and the
    killed file's bytes."""
    folder = tmp_path_factory.mktemp("killed") / "team"
    process = subprocess.Popen(
        [sys.executable, str(TEAM_BAG_SCRIPT), str(folder), str(STEPS), str(CHUNK_BYTES)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = process.stdout.readline() if process.stdout else ""
        assert line == f"written {STEPS}\n", (line, process.stderr.read() if process.stderr else "")
        process.send_signal(signal.SIGKILL)
        assert process.wait(timeout=30) == -signal.SIGKILL
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert sorted(p.name for p in folder.iterdir()) == ["team_0.mcap"], "no metadata.yaml: the recorder never closed"
    return folder, (folder / "team_0.mcap").read_bytes()


def test_a_killed_writer_loses_only_its_unfinished_chunk(killed_team_bag, tmp_path):
    """What reached the disk is every message up to the last finished chunk, and only the one
    chunk in progress (at most CHUNK_BYTES of messages) is missing."""
    folder, killed = killed_team_bag
    copy = tmp_path / "killed_0.mcap"
    copy.write_bytes(killed)
    on_disk = complete_chunk_messages(copy)
    sent = sent_by_topic(STEPS)
    written = [m for topic in TOPICS for m in sent[topic]]
    kept = [m for topic in TOPICS for m in on_disk.get(topic, [])]
    for topic in TOPICS:  # a prefix of each topic, in order
        assert decoded(topic, on_disk[topic]) == sent[topic][: len(on_disk[topic])]
    kept_times = {m[0] for m in kept}
    lost = [m for m in written if m[0] not in kept_times]
    assert lost, "the last chunk was in progress: something must be missing, or the test shows nothing"
    assert min(m[0] for m in lost) > max(kept_times), "only the newest messages are missing"
    lost_bytes = sum(len(serialize_message(m[3])) + MESSAGE_RECORD_OVERHEAD for m in lost)
    assert lost_bytes < CHUNK_BYTES, "more than the one chunk in progress was lost"


def test_reindex_makes_the_killed_folder_a_complete_bag(killed_team_bag, tmp_path, capsys):
    _, killed = killed_team_bag
    folder = tmp_path / "team"
    folder.mkdir()
    (folder / "team_0.mcap").write_bytes(killed)
    with pytest.raises(BagError, match="truncated"):
        open_bag(folder)
    expected = complete_chunk_messages(folder / "team_0.mcap")

    assert bag_main(["reindex", str(folder)]) == 0
    out = capsys.readouterr().out
    total = sum(len(v) for v in expected.values())
    assert f"recovered {total} messages on {len(TOPICS)} topics" in out
    for topic, messages in expected.items():
        assert f"  {topic}" in out and out.split(f"  {topic}")[1].split()[0] == str(len(messages))
    assert "team_0.mcap.orig" in out

    assert sorted(p.name for p in folder.iterdir()) == ["metadata.yaml", "team_0.mcap", "team_0.mcap.orig"]
    assert (folder / "team_0.mcap.orig").read_bytes() == killed, "the original is kept as it was"
    # every message of every complete chunk, with its times, sequence number and bytes (mcap, through the indexes)
    assert stored_messages(folder / "team_0.mcap") == {topic: expected.get(topic, []) for topic in TOPICS}
    with open(folder / "team_0.mcap", "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary.statistics.message_count == total and summary.chunk_indexes
        records = {m.name: m.metadata for m in reader.iter_metadata()}
    rosbag2 = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
    assert rosbag2["custom_data"]["reindexed_from"] == "team_0.mcap.orig"
    for channel in summary.channels.values():  # the recorder's channel metadata, carried over
        assert channel.metadata["topic_type_hash"] == type_hash(TOPICS[channel.topic])
        assert channel.metadata["offered_qos_profiles"] == offered_qos_yaml([QOS])
    # metadata.yaml, rosbags and our reader agree on every count and type
    counts = {topic: len(expected.get(topic, [])) for topic in TOPICS}
    assert metadata_counts(folder) == counts
    rb_counts, rb_types, rb_messages = rosbags_counts_and_types(folder)
    assert rb_counts == counts and rb_types == TOPICS
    bag = open_bag(folder)  # strict
    assert bag.indexed and bag.truncation is None and topic_counts(bag) == counts
    xs = [m.message.x for m in read_messages(bag, ["/leader/state"])]
    assert [s.x for s in rb_messages["/leader/state"]] == xs
    assert xs == [m.x for k in range(len(xs)) for t, m in step_messages(k) if t == "/leader/state"]
    for info in bag.topics.values():  # the schema texts, carried over
        assert info.schema_data == full_definition(info.type_name).encode()

    assert report_main([str(folder), "--out", str(tmp_path / "report")]) == 0
    assert "report: leader RMS" in capsys.readouterr().out


def test_reindex_of_a_complete_bag_says_so_and_changes_nothing(tmp_path, capsys):
    folder = tmp_path / "team"
    with BagWriter(folder, chunk_size=4096) as writer:
        write_steps(writer, 20)
    before = folder_digest(folder)
    assert bag_main(["reindex", str(folder)]) == 0
    out = capsys.readouterr().out
    assert out == f"bag reindex: {folder} is complete (160 messages, summary and metadata.yaml): nothing changed\n"
    assert folder_digest(folder) == before


def test_reindex_is_safe_to_run_again_after_it_was_interrupted(killed_team_bag, tmp_path, capsys, monkeypatch):
    """Stopped after keeping the original and replacing the .mcap, before metadata.yaml: the folder
    is still a readable bag, and a second run finishes it from the new file."""
    _, killed = killed_team_bag
    folder = tmp_path / "team"
    folder.mkdir()
    (folder / "team_0.mcap").write_bytes(killed)

    monkeypatch.setattr(reindex, "_keep_original", full_disk)  # the step just before metadata.yaml
    assert bag_main(["reindex", str(folder)]) == 1
    assert "cannot rewrite the bag" in capsys.readouterr().err
    monkeypatch.undo()
    assert sorted(p.name for p in folder.iterdir()) == ["team_0.mcap", "team_0.mcap.orig"]
    assert (folder / "team_0.mcap.orig").read_bytes() == killed
    expected = {topic: len(v) for topic, v in complete_chunk_messages(folder / "team_0.mcap.orig").items()}
    assert topic_counts(open_bag(folder)) == expected  # complete already, through its summary

    assert bag_main(["reindex", str(folder)]) == 0
    assert "was complete; wrote its metadata.yaml" in capsys.readouterr().out
    assert metadata_counts(folder) == {topic: expected.get(topic, 0) for topic in TOPICS}
    assert bag_main(["reindex", str(folder)]) == 0
    assert "nothing changed" in capsys.readouterr().out


def test_a_failure_while_writing_the_copy_leaves_the_folder_as_it_was(killed_team_bag, tmp_path, capsys, monkeypatch):
    _, killed = killed_team_bag
    folder = tmp_path / "team"
    folder.mkdir()
    (folder / "team_0.mcap").write_bytes(killed)

    monkeypatch.setattr(reindex, "raw_records", full_disk)
    assert bag_main(["reindex", str(folder)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"cmas bag: error: {folder}: cannot rewrite the bag") and "No space left" in err
    assert err.count("\n") == 1
    assert sorted(p.name for p in folder.iterdir()) == ["team_0.mcap"]
    assert (folder / "team_0.mcap").read_bytes() == killed


#: metadata.yaml texts a bag folder may be left with that say nothing usable about it
UNUSABLE_METADATA = {
    "empty": "",
    "not yaml": "rosbag2_bagfile_information: [unclosed\n",
    "not a bag's": "just: a mapping\n",
    "names a missing file": "rosbag2_bagfile_information:\n  relative_file_paths: [other_0.mcap]\n",
}


@pytest.mark.parametrize("text", UNUSABLE_METADATA.values(), ids=UNUSABLE_METADATA.keys())
def test_reindex_rebuilds_an_unusable_metadata_yaml_of_a_killed_bag(killed_team_bag, tmp_path, capsys, text):
    _, killed = killed_team_bag
    folder = tmp_path / "team"
    folder.mkdir()
    (folder / "team_0.mcap").write_bytes(killed)
    (folder / "metadata.yaml").write_text(text)
    expected = {topic: len(v) for topic, v in complete_chunk_messages(folder / "team_0.mcap").items()}

    assert bag_main(["reindex", str(folder)]) == 0, capsys.readouterr().err
    assert "rewrote it complete" in capsys.readouterr().out
    assert sorted(p.name for p in folder.iterdir()) == [
        "metadata.yaml",
        "metadata.yaml.orig",
        "team_0.mcap",
        "team_0.mcap.orig",
    ]
    assert (folder / "metadata.yaml.orig").read_text() == text, "the old metadata.yaml is kept as it was"
    assert metadata_counts(folder) == {topic: expected.get(topic, 0) for topic in TOPICS}
    assert topic_counts(open_bag(folder)) == metadata_counts(folder)  # strict: a whole bag now


@pytest.mark.parametrize("text", UNUSABLE_METADATA.values(), ids=UNUSABLE_METADATA.keys())
def test_reindex_rebuilds_an_unusable_metadata_yaml_of_a_complete_bag(tmp_path, capsys, text):
    folder = tmp_path / "team"
    with BagWriter(folder, chunk_size=4096) as writer:
        write_steps(writer, 20)
    mcap_bytes = (folder / "team_0.mcap").read_bytes()
    (folder / "metadata.yaml").write_text(text)

    assert bag_main(["reindex", str(folder)]) == 0, capsys.readouterr().err
    assert "team_0.mcap was complete; wrote its metadata.yaml" in capsys.readouterr().out
    assert (folder / "team_0.mcap").read_bytes() == mcap_bytes, "a complete .mcap is not rewritten"
    assert (folder / "metadata.yaml.orig").read_text() == text
    assert metadata_counts(folder) == topic_counts(open_bag(folder)) and sum(metadata_counts(folder).values()) == 160
    assert bag_main(["reindex", str(folder)]) == 0
    assert "nothing changed" in capsys.readouterr().out


def test_reindex_of_a_folder_of_two_mcaps_and_an_unusable_metadata_yaml_names_them(tmp_path, capsys):
    folder = tmp_path / "team"
    with BagWriter(folder, chunk_size=4096) as writer:
        write_steps(writer, 5)
    (folder / "other_0.mcap").write_bytes((folder / "team_0.mcap").read_bytes())
    (folder / "metadata.yaml").write_text("")
    before = folder_digest(folder)
    assert bag_main(["reindex", str(folder)]) == 1
    err = capsys.readouterr().err
    assert "holds 2 .mcap files (other_0.mcap, team_0.mcap)" in err and err.count("\n") == 1, err
    assert folder_digest(folder) == before


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda tmp: tmp / "missing", "the path does not exist"),
        (lambda tmp: (tmp / "empty").mkdir() or tmp / "empty", "has no .mcap file"),
        (lambda tmp: (tmp / "notes.txt").write_text("x") and tmp / "notes.txt", "is a file: give the bag folder"),
        (
            lambda tmp: (
                (tmp / "fake").mkdir() or (tmp / "fake" / "fake_0.mcap").write_text("not a bag") and tmp / "fake"
            ),
            "is not an MCAP file",
        ),
    ],
    ids=["missing", "no mcap", "a file", "not mcap"],
)
def test_reindex_of_a_non_bag_is_one_clear_error_line(tmp_path, capsys, make, words):
    target = make(tmp_path)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert bag_main(["reindex", str(target)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("cmas bag: error: ") and words in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_cmas_bag_needs_an_action(capsys):
    assert bag_main([]) == 1
    assert "ACTION" in capsys.readouterr().err


# -- the real recorder node, killed mid-recording ----------------------------------------------------


@pytest.mark.ros
@pytest.mark.processes
def test_a_killed_recorder_is_recovered_with_every_message_of_its_finished_chunks(ros_context, executor, tmp_path):
    bag_dir, log = tmp_path / "bag", tmp_path / "recorder.log"
    talker = rclpy.create_node("talker", context=ros_context)
    chatter = talker.create_publisher(String, "/chatter", 1000)
    executor.add_node(talker)
    command = [
        sys.executable,
        "-m",
        "cmas_tools.bag.recorder_node",
        "--ros-args",
        "-p",
        f"output:={bag_dir}",
        "-p",
        "topics:=[/chatter]",
    ]
    mcap_file = bag_dir / "bag_0.mcap"

    def on_disk() -> int:
        return len(complete_chunk_messages(mcap_file).get("/chatter", [])) if mcap_file.is_file() else 0

    with open(log, "w") as out:
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ))
    try:
        assert spin_until(executor, lambda: chatter.get_subscription_count() >= 1, timeout=30), log.read_text()
        for k in range(40):
            chatter.publish(String(data=f"message {k}"))
        # the recorder finishes a chunk at every discovery poll (twice a second): wait until these are on disk
        assert spin_until(executor, lambda: on_disk() >= 40, timeout=30), log.read_text()
        for k in range(40, 60):
            chatter.publish(String(data=f"message {k}"))
        executor.spin_once(timeout_sec=0.01)
        process.send_signal(signal.SIGKILL)
        assert process.wait(timeout=30) == -signal.SIGKILL
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()

    assert sorted(p.name for p in bag_dir.iterdir()) == ["bag_0.mcap"]
    expected = complete_chunk_messages(mcap_file)["/chatter"]
    assert len(expected) >= 40
    assert bag_main(["reindex", str(bag_dir)]) == 0
    recovered = stored_messages(mcap_file)["/chatter"]
    assert recovered[: len(expected)] == expected  # every message of every finished chunk
    bag = open_bag(bag_dir)
    texts = [m.message.data for m in read_messages(bag)]
    assert texts == [f"message {k}" for k in range(len(texts))], "a contiguous prefix of what was sent"
    assert metadata_counts(bag_dir) == {"/chatter": len(texts)}
    rb_counts, rb_types, rb_messages = rosbags_counts_and_types(bag_dir)
    assert rb_counts == {"/chatter": len(texts)} and rb_types == {"/chatter": "std_msgs/msg/String"}
    assert [m.data for m in rb_messages["/chatter"]] == texts
