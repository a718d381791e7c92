"""The recorder's MCAP path (cmas_tools.bag.mcap_file) writes the file the mcap library writes, byte for byte."""

from __future__ import annotations

import io
import random

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from cmas_tools.bag.mcap_file import McapFile
from cmas_tools.bag.writer import BagWriter

NEVER = 2**62  # BagWriter's chunk size for the library: it never ends a chunk by itself


def write_sequence(writer, seed: int = 7) -> None:
    """Schemas and channels registered between messages, messages out of time order and on a
    channel that never gets one, several explicit flushes (one with nothing in the chunk), the
    metadata record while a chunk is open, then the end."""
    rng = random.Random(seed)
    writer.start(profile="ros2", library="test")
    schema = writer.register_schema(name="pkg/msg/A", encoding="ros2msg", data=b"int32 a\n")
    channels = [
        writer.register_channel(topic="/a", message_encoding="cdr", schema_id=schema, metadata={"k": "v"}),
        writer.register_channel(topic="/silent", message_encoding="cdr", schema_id=schema, metadata={}),
    ]
    writer.flush()  # nothing in the chunk yet: no chunk written
    t = 1_000_000_000
    for step in range(600):
        if step == 150:
            second = writer.register_schema(name="pkg/msg/B", encoding="ros2msg", data=b"float64 b\n")
            channels.append(writer.register_channel(topic="/b", message_encoding="cdr", schema_id=second, metadata={}))
        t += rng.randrange(-50_000, 2_000_000)  # receive times are not monotonic
        channel = rng.choice([channels[0]] + channels[2:])
        size = rng.randrange(0, 300)
        writer.add_message(
            channel_id=channel,
            log_time=t,
            data=rng.randbytes(size),
            publish_time=t - rng.randrange(0, 10_000),
            sequence=step * 3 + 2**32 - 5 if step % 97 == 0 else step,  # some sequences wrap past 2^32
        )
        if step % 137 == 136:
            writer.flush()
    writer.add_metadata("rosbag2", {"serialized_metadata": "version: 9\n"})
    writer.finish()


def file_bytes() -> bytes:
    stream = io.BytesIO()
    write_sequence(McapFile(stream))
    return stream.getvalue()


class WrappingSequence:
    """McapFile takes the sequence modulo 2^32 itself; the library needs it done first."""

    def __init__(self, writer):
        self.writer = writer

    def __getattr__(self, name):
        return getattr(self.writer, name)

    def add_message(self, *, sequence: int, **fields) -> None:
        self.writer.add_message(sequence=sequence & 0xFFFFFFFF, **fields)


def test_the_file_is_the_librarys_byte_for_byte():
    reference = io.BytesIO()
    write_sequence(WrappingSequence(Writer(reference, chunk_size=NEVER, compression=CompressionType.NONE)))
    assert file_bytes() == reference.getvalue()


def test_the_file_reads_back_whole_with_its_summary():
    reader = make_reader(io.BytesIO(file_bytes()), validate_crcs=True)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    messages = list(reader.iter_messages())
    assert len(messages) == 600 == summary.statistics.message_count
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) == 5
    by_topic = {channel.topic: channel.id for channel in summary.channels.values()}
    assert by_topic["/silent"] not in summary.statistics.channel_message_counts


def test_a_bag_writer_file_changes_nothing_but_the_path(tmp_path, monkeypatch):
    """The bag a BagWriter writes is the same whichever path writes its MCAP records."""

    def write(parent):
        folder = parent / "bag"
        with BagWriter(folder, flush_interval_s=float("inf"), ros_distro="jazzy") as bag:
            bag.add_topic("/a", "std_msgs/msg/Int32", "[]", "RIHS01_0", schema_data=b"int32 data\n")
            for i in range(300):
                bag.write("/a", i.to_bytes(4, "little"), 10 + i, 5 + i, sequence=i)
                if i == 150:
                    bag.flush()
        return (folder / "bag_0.mcap").read_bytes(), (folder / "metadata.yaml").read_text()

    ours = write(tmp_path / "fast")
    monkeypatch.setenv("CMAS_SLOW_PATHS", "recorder-wire")
    assert write(tmp_path / "library") == ours
