"""Read rosbag2-style MCAP bags: a bag folder (``metadata.yaml`` + ``.mcap``) or a bare ``.mcap``.

No rclpy at import; decoding imports the message classes (``pkg.msg``) and
``rclpy.serialization`` when first needed.

- :func:`open_bag` checks the file and reads its summary (topics, types, counts, QoS), raising
  :class:`BagError` with one clear message for a missing path, a file that is not MCAP, or a
  truncated file (a killed recorder): then it says how many bytes and messages could be read, and
  of which topics. ``allow_truncated=True`` opens such a file anyway, over its readable part.
- :func:`read_messages` yields :class:`BagMessage` tuples ``(topic, type_name, log_time_ns,
  publish_time_ns, message)`` in log-time order.
- :func:`require_topics`, :func:`topic_counts`, :func:`topic_types`, :func:`channel_qos`.
"""

from __future__ import annotations

import importlib
import io
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml

MCAP_MAGIC = b"\x89MCAP0\r\n"
METADATA_FILE = "metadata.yaml"

# MCAP opcodes this module reads itself.
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_METADATA, _OP_FOOTER = 0x03, 0x04, 0x05, 0x06, 0x0C, 0x02
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # start time, end time, uncompressed size, uncompressed crc


class BagError(Exception):
    """A bag cannot be read as asked: the message says which file and what is wrong."""


class BagMessage(NamedTuple):
    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    message: Any  # the decoded message, or the CDR bytes with decode=False


@dataclass(frozen=True)
class TopicInfo:
    name: str
    type_name: str
    message_count: int
    offered_qos_profiles: str  # the channel's YAML text, as recorded
    type_hash: str


@dataclass(frozen=True)
class Truncation:
    """What could be read of a truncated ``.mcap``."""

    file_size: int
    bytes_read: int  # end of the last complete record recovered
    message_count: int
    topic_counts: dict[str, int]

    def describe(self) -> str:
        topics = ", ".join(f"{name} {count}" for name, count in sorted(self.topic_counts.items()) if count)
        return (
            f"read {self.bytes_read} of {self.file_size} bytes, {self.message_count} messages"
            f" ({topics or 'no topic has messages'})"
        )


@dataclass
class Bag:
    """An opened bag: its ``.mcap`` file, topics and time span. Holds no open file."""

    path: Path  # the .mcap file
    folder: Path | None  # the bag folder, if opened as one
    topics: dict[str, TopicInfo]
    message_count: int
    start_ns: int
    end_ns: int
    metadata: dict | None  # rosbag2 bag metadata (the MCAP 'rosbag2' record, else metadata.yaml)
    truncation: Truncation | None = None
    _salvaged: list | None = field(default=None, repr=False)  # (log, publish, topic, data) of a truncated file

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns


# -- opening ------------------------------------------------------------------------------


def open_bag(path: Path | str, *, allow_truncated: bool = False) -> Bag:
    """Open a bag folder or a bare ``.mcap`` file; :class:`BagError` if it cannot be read whole."""
    given = Path(path)
    if not given.exists():
        raise BagError(f"no bag at {given}: the path does not exist")
    folder, mcap_path = _locate_mcap(given)
    file_size = mcap_path.stat().st_size
    with open(mcap_path, "rb") as stream:
        head = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            shown = head[:8] if head else b"(empty file)"
            raise BagError(f"{mcap_path} is not an MCAP file: it starts with {shown!r}, not the MCAP magic")
        summary = _read_summary(stream, file_size)
        if summary is not None:
            bag = _bag_from_summary(mcap_path, folder, summary)
            bag.metadata = _read_rosbag2_record(stream, summary) or _read_metadata_yaml(folder)
            return bag
        scan = _scan(stream, file_size)
    bag = _bag_from_scan(mcap_path, folder, scan)
    if scan.complete:  # a finished file without a summary section
        return bag
    bag.metadata = _read_metadata_yaml(folder)
    if not allow_truncated:
        raise BagError(
            f"{mcap_path} is truncated (the recorder did not finish it): {bag.truncation.describe()}; "
            f"open it with allow_truncated=True to use what was read"
        )
    return bag


def _locate_mcap(given: Path) -> tuple[Path | None, Path]:
    if given.is_file():
        return None, given
    if not given.is_dir():
        raise BagError(f"{given} is neither a bag folder nor an .mcap file")
    listed = _read_metadata_yaml(given)
    if listed and listed.get("relative_file_paths"):
        names = list(listed["relative_file_paths"])
    else:
        names = sorted(p.name for p in given.glob("*.mcap"))
    if not names:
        raise BagError(f"bag folder {given} has no .mcap file")
    if len(names) > 1:
        raise BagError(f"bag folder {given} is split into {len(names)} files ({', '.join(names)}); only one is supported")
    mcap_path = given / names[0]
    if not mcap_path.is_file():
        raise BagError(f"bag folder {given}: {METADATA_FILE} lists {names[0]}, which does not exist")
    return given, mcap_path


def _read_metadata_yaml(folder: Path | None) -> dict | None:
    if folder is None or not (folder / METADATA_FILE).is_file():
        return None
    path = folder / METADATA_FILE
    try:
        loaded = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise BagError(f"{path} is not valid YAML: {exc}") from None
    if not isinstance(loaded, dict) or not isinstance(loaded.get("rosbag2_bagfile_information"), dict):
        raise BagError(f"{path} has no 'rosbag2_bagfile_information' mapping")
    return loaded["rosbag2_bagfile_information"]


def _read_summary(stream, file_size: int):
    """The mcap Summary of a finished, indexed file; None when there is none to trust."""
    from mcap.exceptions import McapError
    from mcap.reader import SeekingReader

    if file_size < 2 * len(MCAP_MAGIC) + 9:
        return None
    stream.seek(-len(MCAP_MAGIC), io.SEEK_END)
    if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return None
    try:
        stream.seek(0)
        summary = SeekingReader(stream).get_summary()
    except (McapError, struct.error, ValueError, EOFError):
        return None
    if summary is None or summary.statistics is None or not summary.chunk_indexes and summary.statistics.message_count:
        return None
    return summary


def _bag_from_summary(mcap_path: Path, folder: Path | None, summary) -> Bag:
    stats = summary.statistics
    topics = {}
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        topics[channel.topic] = TopicInfo(
            name=channel.topic,
            type_name=schema.name if schema else "",
            message_count=stats.channel_message_counts.get(channel.id, 0),
            offered_qos_profiles=channel.metadata.get("offered_qos_profiles", ""),
            type_hash=channel.metadata.get("topic_type_hash", ""),
        )
    return Bag(
        path=mcap_path,
        folder=folder,
        topics=topics,
        message_count=stats.message_count,
        start_ns=stats.message_start_time,
        end_ns=stats.message_end_time,
        metadata=None,
    )


def _read_rosbag2_record(stream, summary) -> dict | None:
    from mcap.records import Metadata
    from mcap.data_stream import ReadDataStream

    for index in summary.metadata_indexes:
        if index.name != "rosbag2":
            continue
        stream.seek(index.offset + _RECORD_HEAD.size)
        record = Metadata.read(ReadDataStream(stream))
        text = record.metadata.get("serialized_metadata")
        if text:
            try:
                loaded = yaml.safe_load(text)
            except yaml.YAMLError as exc:
                raise BagError(f"{stream.name}: the rosbag2 metadata record is not valid YAML: {exc}") from None
            return loaded if isinstance(loaded, dict) else None
    return None


# -- linear scan: files without a summary, truncated files ---------------------------------


@dataclass
class _Scan:
    schemas: dict[int, str] = field(default_factory=dict)  # id -> type name
    channels: dict[int, tuple[str, int, dict]] = field(default_factory=dict)  # id -> (topic, schema id, metadata)
    messages: list = field(default_factory=list)  # (log, publish, channel id, data)
    metadata: dict | None = None
    bytes_read: int = len(MCAP_MAGIC)
    file_size: int = 0
    complete: bool = False


def _scan(stream, file_size: int) -> _Scan:
    """Read every complete record from the start; stop at the footer or at the first incomplete one."""
    stream.seek(0)
    data = memoryview(stream.read())
    scan = _Scan(file_size=file_size)
    offset = len(MCAP_MAGIC)
    try:
        for opcode, body, end in _records(data, offset, len(data)):
            if opcode == _OP_CHUNK:
                chunk_end = _scan_chunk(body, scan, base=end - len(body))
                if chunk_end is not None:  # a chunk cut short: keep its complete records, then stop
                    scan.bytes_read = chunk_end
                    return scan
            else:
                _scan_record(opcode, body, scan)
            scan.bytes_read = end
            if opcode == _OP_FOOTER:
                scan.complete = True
                return scan
        # The records ran out before the footer: look inside a trailing partial chunk.
        tail = scan.bytes_read
        if len(data) - tail > _RECORD_HEAD.size:
            opcode, _ = _RECORD_HEAD.unpack_from(data, tail)
            if opcode == _OP_CHUNK:
                start = tail + _RECORD_HEAD.size
                end = _scan_chunk(data[start:], scan, base=start)
                scan.bytes_read = end if end is not None else len(data)
    except (struct.error, UnicodeDecodeError, ValueError):
        pass  # garbage after the last good record: what was read stands
    return scan


def _records(data: memoryview, offset: int, end: int) -> Iterator[tuple[int, memoryview, int]]:
    """Complete records ``(opcode, body, end offset)`` in ``data[offset:end]``."""
    while offset + _RECORD_HEAD.size <= end:
        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
        body_start = offset + _RECORD_HEAD.size
        if body_start + length > end:
            return
        yield opcode, data[body_start : body_start + length], body_start + length
        offset = body_start + length


def _scan_chunk(body: memoryview, scan: _Scan, base: int) -> int | None:
    """Read a chunk's records; None if it was whole, else the file offset its complete records reach."""
    pos = _CHUNK_HEAD.size  # start and end times, uncompressed size and crc: not needed here
    (name_length,) = struct.unpack_from("<I", body, pos)
    compression = bytes(body[pos + 4 : pos + 4 + name_length]).decode()
    pos += 4 + name_length
    (records_length,) = struct.unpack_from("<Q", body, pos)
    pos += 8
    records = body[pos : pos + records_length]
    whole = len(records) == records_length
    if compression:
        if not whole:
            return base  # a compressed chunk cut short cannot be read at all
        records = memoryview(_decompress(compression, bytes(records)))
    reached = 0
    for opcode, record_body, end in _records(records, 0, len(records)):
        _scan_record(opcode, record_body, scan)
        reached = end
    if whole:
        return None
    return base + pos + reached


def _decompress(compression: str, data: bytes) -> bytes:
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=1 << 31)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _prefixed_string(body: memoryview, pos: int) -> tuple[str, int]:
    (length,) = struct.unpack_from("<I", body, pos)
    return bytes(body[pos + 4 : pos + 4 + length]).decode("utf-8"), pos + 4 + length


def _string_map(body: memoryview, pos: int) -> tuple[dict, int]:
    (length,) = struct.unpack_from("<I", body, pos)
    end = pos + 4 + length
    pos += 4
    result = {}
    while pos < end:
        key, pos = _prefixed_string(body, pos)
        value, pos = _prefixed_string(body, pos)
        result[key] = value
    return result, end


def _scan_record(opcode: int, body: memoryview, scan: _Scan) -> None:
    if opcode == _OP_MESSAGE:
        channel_id, _, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
        scan.messages.append((log_time, publish_time, channel_id, bytes(body[_MESSAGE_HEAD.size :])))
    elif opcode == _OP_CHANNEL:
        (channel_id, schema_id) = struct.unpack_from("<HH", body, 0)
        topic, pos = _prefixed_string(body, 4)
        _, pos = _prefixed_string(body, pos)  # message encoding
        metadata, _ = _string_map(body, pos)
        scan.channels[channel_id] = (topic, schema_id, metadata)
    elif opcode == _OP_SCHEMA:
        (schema_id,) = struct.unpack_from("<H", body, 0)
        name, _ = _prefixed_string(body, 2)
        scan.schemas[schema_id] = name
    elif opcode == _OP_METADATA:
        name, pos = _prefixed_string(body, 0)
        if name == "rosbag2":
            values, _ = _string_map(body, pos)
            text = values.get("serialized_metadata")
            loaded = yaml.safe_load(text) if text else None
            scan.metadata = loaded if isinstance(loaded, dict) else None


def _bag_from_scan(mcap_path: Path, folder: Path | None, scan: _Scan) -> Bag:
    counts: dict[int, int] = {channel_id: 0 for channel_id in scan.channels}
    salvaged = []
    for log_time, publish_time, channel_id, data in scan.messages:
        if channel_id not in scan.channels:
            continue  # a message whose channel record was lost: it cannot be named
        counts[channel_id] += 1
        salvaged.append((log_time, publish_time, scan.channels[channel_id][0], data))
    salvaged.sort(key=lambda item: item[0])
    topics = {}
    for channel_id, (topic, schema_id, metadata) in scan.channels.items():
        topics[topic] = TopicInfo(
            name=topic,
            type_name=scan.schemas.get(schema_id, ""),
            message_count=counts[channel_id],
            offered_qos_profiles=metadata.get("offered_qos_profiles", ""),
            type_hash=metadata.get("topic_type_hash", ""),
        )
    truncation = None
    if not scan.complete:
        truncation = Truncation(
            file_size=scan.file_size,
            bytes_read=scan.bytes_read,
            message_count=len(salvaged),
            topic_counts={topic: info.message_count for topic, info in topics.items()},
        )
    return Bag(
        path=mcap_path,
        folder=folder,
        topics=topics,
        message_count=len(salvaged),
        start_ns=salvaged[0][0] if salvaged else 0,
        end_ns=salvaged[-1][0] if salvaged else 0,
        metadata=scan.metadata,
        truncation=truncation,
        _salvaged=salvaged,
    )


# -- queries ------------------------------------------------------------------------------


def _where(bag: Bag) -> str:
    return str(bag.folder or bag.path)


def require_topics(bag: Bag, topics: Iterable[str]) -> None:
    """:class:`BagError` naming every topic of ``topics`` the bag does not have."""
    missing = [topic for topic in topics if topic not in bag.topics]
    if missing:
        present = ", ".join(sorted(bag.topics)) or "none"
        raise BagError(f"bag {_where(bag)} lacks topic(s) {', '.join(missing)} (it has: {present})")


def topic_counts(bag: Bag) -> dict[str, int]:
    """Messages per topic."""
    return {name: info.message_count for name, info in bag.topics.items()}


def topic_types(bag: Bag) -> dict[str, str]:
    """Type name (``pkg/msg/Type``) per topic."""
    return {name: info.type_name for name, info in bag.topics.items()}


def channel_qos(bag: Bag, topic: str) -> list[dict]:
    """The recorded publishers' QoS profiles of ``topic`` (rosbag2 keys: history, depth, ...)."""
    require_topics(bag, [topic])
    text = bag.topics[topic].offered_qos_profiles
    if not text:
        return []
    try:
        loaded = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f"bag {_where(bag)}: offered_qos_profiles of {topic} is not valid YAML: {exc}") from None
    if not isinstance(loaded, list):
        raise BagError(f"bag {_where(bag)}: offered_qos_profiles of {topic} is not a list")
    return loaded


_message_classes: dict[str, type] = {}


def message_class(type_name: str) -> type:
    """The Python message class of ``pkg/msg/Type`` (imported from ``pkg.msg``)."""
    cls = _message_classes.get(type_name)
    if cls is None:
        parts = type_name.split("/")
        if len(parts) != 3 or parts[1] != "msg":
            raise BagError(f"cannot decode type {type_name!r}: not a 'pkg/msg/Type' message type")
        try:
            cls = getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
        except (ImportError, AttributeError) as exc:
            raise BagError(f"cannot decode {type_name}: its Python message class is not importable ({exc})") from None
        _message_classes[type_name] = cls
    return cls


def read_messages(bag: Bag, topics: Iterable[str] | None = None, decode: bool = True) -> Iterator[BagMessage]:
    """Yield the messages of ``topics`` (all if None) in log-time order, decoded unless ``decode=False``."""
    wanted = None if topics is None else list(topics)
    if wanted is not None:
        require_topics(bag, wanted)
    types = topic_types(bag)
    if not decode:
        for topic, log_time, publish_time, data in _raw_messages(bag, wanted):
            yield BagMessage(topic, types[topic], log_time, publish_time, data)
        return
    from rclpy.serialization import deserialize_message

    classes = {topic: message_class(types[topic]) for topic in (wanted or types) if bag.topics[topic].message_count}
    for topic, log_time, publish_time, data in _raw_messages(bag, wanted):
        yield BagMessage(topic, types[topic], log_time, publish_time, deserialize_message(data, classes[topic]))


def _raw_messages(bag: Bag, topics: list[str] | None) -> Iterator[tuple[str, int, int, bytes]]:
    if bag._salvaged is not None:
        selected = None if topics is None else set(topics)
        for log_time, publish_time, topic, data in bag._salvaged:
            if selected is None or topic in selected:
                yield topic, log_time, publish_time, data
        return
    from mcap.reader import SeekingReader

    with open(bag.path, "rb") as stream:
        reader = SeekingReader(stream)
        for _, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
            yield channel.topic, message.log_time, message.publish_time, message.data
