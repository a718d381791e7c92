"""Read rosbag2-style MCAP bags: a bag folder (``metadata.yaml`` + ``.mcap``) or a bare ``.mcap``.

No rclpy at import; decoding imports the message classes (``pkg.msg``) and
``rclpy.serialization`` when first needed.

- :func:`open_bag` checks the file and reads its summary (topics, types, counts, QoS), raising
  :class:`BagError` with one clear message for a missing path, a file that is not MCAP, a
  truncated file (a killed recorder): then it says how many bytes and messages could be read, and
  of which topics; or a damaged one (bytes changed after they were written: a chunk that fails
  its CRC, a record that cannot be parsed, an index that does not match its chunk), naming where.
  Every chunk's CRC is checked at opening, so a damaged bag is refused before anything is read
  from it, never read as if it were whole. ``allow_truncated=True`` opens such a file anyway,
  over its readable part: every intact chunk (damaged ones are skipped and named).
- :func:`read_messages` yields :class:`BagMessage` tuples ``(topic, type_name, log_time_ns,
  publish_time_ns, message)`` in log-time order; :func:`raw_records` the stored records
  (:class:`RawRecord`: CDR bytes and sequence number too), to copy a bag.
- :func:`require_topics`, :func:`topic_counts`, :func:`topic_types`, :func:`channel_qos`,
  :func:`read_metadata_yaml`.
"""

from __future__ import annotations

import importlib
import io
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, ChunkIndex, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk, get_chunk_data_stream

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: libyaml's safe loader where PyYAML has it: a bag's metadata lists every topic's QoS, and the
#: pure-Python loader took seconds for a 100-robot bag
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _load_yaml(text: str):
    """``yaml.safe_load`` of ``text``, by libyaml when available (the same safe subset)."""
    return yaml.load(text, Loader=_YAML_LOADER)  # noqa: S506 (a safe loader)


METADATA_FILE = "metadata.yaml"
RECORD_HEAD = struct.Struct("<BQ")  # a record's opcode and length
FOOTER_RECORD = RECORD_HEAD.size + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc


class BagError(Exception):
    """A bag cannot be read as asked: the message says which file and what is wrong."""


class BagIncompleteError(BagError):
    """A truncated or damaged bag, refused unless opened with ``allow_truncated`` (then its readable
    part is used); :meth:`message` says so in the caller's terms."""

    def __init__(self, problem: str, usable: str):
        super().__init__(problem, usable)
        self.problem, self.usable = problem, usable

    def __str__(self) -> str:
        return self.message("open it with allow_truncated=True")

    def message(self, allow: str) -> str:
        """The refusal, with ``allow`` as the way to use what can be read (a command: its option)."""
        return f"{self.problem}; {allow} to use {self.usable}"


class BagMessage(NamedTuple):
    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    message: Any  # the decoded message, or the CDR bytes with decode=False


class RawRecord(NamedTuple):
    """One message as stored: topic, times (ns), the publisher's sequence number, CDR bytes."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass(frozen=True)
class TopicInfo:
    name: str
    type_name: str
    message_count: int
    offered_qos_profiles: str  # the channel's YAML text, as recorded
    type_hash: str
    schema_data: bytes = b""  # the type's full definition, as the bag holds it


@dataclass(frozen=True)
class Truncation:
    """What could be read of a truncated ``.mcap``."""

    file_size: int
    bytes_read: int  # end of the last complete record recovered
    message_count: int
    topic_counts: dict[str, int]
    damaged: tuple[str, ...] = ()  # the damaged records skipped, each "<what> at byte <n> (<why>)"

    def describe(self) -> str:
        topics = ", ".join(f"{name} {count}" for name, count in sorted(self.topic_counts.items()) if count)
        skipped = f"; skipped as damaged: {', '.join(self.damaged)}" if self.damaged else ""
        return (
            f"read {self.bytes_read} of {self.file_size} bytes, {self.message_count} messages"
            f" ({topics or 'no topic has messages'}){skipped}"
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
    _salvaged: list | None = field(default=None, repr=False)  # (log, publish, topic, data, sequence), no summary

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    @property
    def indexed(self) -> bool:
        """Whether the file was read through its summary section (a finished, indexed file)."""
        return self._salvaged is None


# -- opening ------------------------------------------------------------------------------


def open_bag(path: Path | str, *, allow_truncated: bool = False) -> Bag:
    """Open a bag folder or a bare ``.mcap`` file; :class:`BagError` if it cannot be read whole
    (:class:`BagIncompleteError` if only ``allow_truncated`` would open it)."""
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
        indexed = _read_summary(stream, file_size)
        if indexed is not None:
            reader, summary = indexed
            damaged = _damaged_chunks(stream, summary, file_size)
            if not damaged:
                bag = _bag_from_summary(mcap_path, folder, summary)
                try:
                    bag.metadata = _read_rosbag2_record(reader, mcap_path) or read_metadata_yaml(folder)
                except _BROKEN as exc:
                    raise BagError(f"{mcap_path} is damaged: its metadata records cannot be read ({exc})") from None
                return bag
            if not allow_truncated:
                more = f" (and {len(damaged) - 1} more)" if len(damaged) > 1 else ""
                raise BagIncompleteError(
                    f"{mcap_path} is damaged: {damaged[0]}{more}: its bytes changed after they were written, "
                    "so it cannot be read as a whole",
                    "its intact chunks",
                )
        scan = _scan(stream, file_size)
        finished = _ends_with_magic(stream, file_size)
    bag = _bag_from_scan(mcap_path, folder, scan)
    if scan.complete and not scan.damaged:  # a finished file without a (trustworthy) summary section
        return bag
    if bag.metadata is None:
        bag.metadata = read_metadata_yaml(folder)
    if not allow_truncated:
        assert bag.truncation is not None  # an incomplete or damaged scan always says where it stopped
        what = (
            "is damaged (records that cannot be read)"
            if scan.damaged or finished
            else "is truncated (the recorder did not finish it)"
        )
        raise BagIncompleteError(f"{mcap_path} {what}: {bag.truncation.describe()}", "what was read")
    return bag


def _locate_mcap(given: Path) -> tuple[Path | None, Path]:
    if given.is_file():
        return None, given
    if not given.is_dir():
        raise BagError(f"{given} is neither a bag folder nor an .mcap file")
    listed = read_metadata_yaml(given)
    if listed and listed.get("relative_file_paths"):
        names = list(listed["relative_file_paths"])
    else:
        names = sorted(p.name for p in given.glob("*.mcap"))
    if not names:
        raise BagError(f"bag folder {given} has no .mcap file")
    if len(names) > 1:
        raise BagError(
            f"bag folder {given} is split into {len(names)} files ({', '.join(names)}); only one is supported"
        )
    mcap_path = given / names[0]
    if not mcap_path.is_file():
        raise BagError(f"bag folder {given}: {METADATA_FILE} lists {names[0]}, which does not exist")
    return given, mcap_path


def read_metadata_yaml(folder: Path | None) -> dict | None:
    """The bag metadata of ``folder/metadata.yaml`` (inside its ``rosbag2_bagfile_information``),
    None if there is none; :class:`BagError` if it is not such a file."""
    if folder is None or not (folder / METADATA_FILE).is_file():
        return None
    path = folder / METADATA_FILE
    try:
        loaded = _load_yaml(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise BagError(f"{path} is not valid YAML: {exc}") from None
    if not isinstance(loaded, dict) or not isinstance(loaded.get("rosbag2_bagfile_information"), dict):
        raise BagError(f"{path} has no 'rosbag2_bagfile_information' mapping")
    return loaded["rosbag2_bagfile_information"]


# What reading bytes cut short or changed can raise (a length read as 2**63 cannot even be asked for).
_BROKEN = (McapError, struct.error, UnicodeDecodeError, ValueError, OverflowError, EOFError, yaml.YAMLError)


def _ends_with_magic(stream, file_size: int) -> bool:
    """Whether the file ends as a finished MCAP file does (so a record it cannot read is damage, not a cut)."""
    if file_size < 2 * len(MCAP_MAGIC):
        return False
    stream.seek(file_size - len(MCAP_MAGIC))
    return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def _summary_crc_holds(stream, file_size: int) -> bool:
    """Whether the summary section and the footer match the footer's CRC (0: none was written)."""
    start = file_size - len(MCAP_MAGIC) - FOOTER_RECORD
    stream.seek(start)
    footer = stream.read(FOOTER_RECORD)
    opcode, length = RECORD_HEAD.unpack_from(footer)
    summary_start, _, summary_crc = struct.unpack_from("<QQI", footer, RECORD_HEAD.size)
    if opcode != Opcode.FOOTER or length != FOOTER_RECORD - RECORD_HEAD.size or summary_start > start:
        return False
    if summary_crc == 0:
        return True
    first = summary_start if summary_start else start  # the CRC covers the summary and the footer up to itself
    stream.seek(first)
    return zlib.crc32(stream.read(start + FOOTER_RECORD - 4 - first)) == summary_crc


def _read_summary(stream, file_size: int):
    """A reader and the mcap Summary of a finished, indexed file; None when there is none to trust."""
    if file_size < 2 * len(MCAP_MAGIC) + FOOTER_RECORD or not _ends_with_magic(stream, file_size):
        return None
    try:
        if not _summary_crc_holds(stream, file_size):
            return None  # a damaged summary: the records themselves are read instead
        stream.seek(0)
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
    except (*_BROKEN, OSError):
        return None
    if summary is None or summary.statistics is None or not summary.chunk_indexes and summary.statistics.message_count:
        return None
    return reader, summary


def _damaged_chunks(stream, summary, file_size: int) -> list[str]:
    """Every chunk the summary indexes that is not as written: "the chunk at byte <n> (<why>)"."""
    damaged = []
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        problem = _chunk_problem(stream, index, file_size)
        if problem is not None:
            damaged.append(f"the chunk at byte {index.chunk_start_offset} ({problem})")
    return damaged


def _chunk_problem(stream, index: ChunkIndex, file_size: int) -> str | None:
    start, length = index.chunk_start_offset, index.chunk_length
    if start < len(MCAP_MAGIC) or length < RECORD_HEAD.size or start + length > file_size:
        return "its index points outside the file"
    stream.seek(start)
    record = stream.read(length)
    opcode, body = RECORD_HEAD.unpack_from(record)
    if opcode != Opcode.CHUNK or RECORD_HEAD.size + body != length:
        return "its record does not match its index"
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(record[RECORD_HEAD.size :])))
        if chunk.uncompressed_crc:
            get_chunk_data_stream(chunk, validate_crc=True)
        else:  # written without a CRC: every record in it must at least parse
            breakup_chunk(chunk)
    except CRCValidationError:
        return "its data fails its CRC check"
    except _BROKEN as exc:
        return f"it cannot be parsed: {type(exc).__name__}"
    return None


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
            schema_data=schema.data if schema else b"",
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


def _read_rosbag2_record(reader, mcap_path: Path) -> dict | None:
    for record in reader.iter_metadata():
        text = record.metadata.get("serialized_metadata") if record.name == "rosbag2" else None
        if text:
            try:
                loaded = _load_yaml(text)
            except yaml.YAMLError as exc:
                raise BagError(f"{mcap_path}: the rosbag2 metadata record is not valid YAML: {exc}") from None
            return loaded if isinstance(loaded, dict) else None
    return None


# -- linear scan: files without a summary, truncated files ---------------------------------

#: The records a scan takes, by opcode (every other record is stepped over by its length).
_SCANNED: dict[int, Any] = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata}


@dataclass
class _Scan:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: dict | None = None
    bytes_read: int = len(MCAP_MAGIC)
    file_size: int = 0
    complete: bool = False
    damaged: list[str] = field(default_factory=list)

    def take(self, record) -> None:
        if isinstance(record, Message):
            self.messages.append(record)
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Metadata) and record.name == "rosbag2":
            text = record.metadata.get("serialized_metadata")
            try:
                loaded = _load_yaml(text) if text else None
            except yaml.YAMLError:
                loaded = None  # the folder's metadata.yaml, if any, is read instead
            self.metadata = loaded if isinstance(loaded, dict) else None


def _parse_record(opcode: int, body: bytes) -> list:
    """The records a scan takes from one record (a chunk's records, CRC checked); [] for the others."""
    data = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.CHUNK:
        return breakup_chunk(Chunk.read(data), validate_crc=True)
    if opcode == Opcode.MESSAGE:
        return [Message.read(data, len(body))]
    kind = _SCANNED.get(opcode)
    return [kind.read(data)] if kind is not None else []


def _scan(stream, file_size: int) -> _Scan:
    """Read every complete record from the start; stop at the end of the data section (or the footer,
    in a file without one) or at the first incomplete record.
    A record that lies within the file but cannot be parsed (or a chunk that fails its CRC) is
    skipped and noted in ``damaged``: the records after it are still read."""
    scan = _Scan(file_size=file_size)
    position = len(MCAP_MAGIC)
    while True:
        stream.seek(position)
        head = stream.read(RECORD_HEAD.size)
        if len(head) < RECORD_HEAD.size:
            return scan
        opcode, length = RECORD_HEAD.unpack(head)
        end = position + RECORD_HEAD.size + length
        if end > file_size:  # cut short: what was read stands; a chunk cut short may hold more
            if opcode == Opcode.CHUNK:
                _scan_cut_chunk(stream, scan)
            return scan
        try:
            records = _parse_record(opcode, stream.read(length))
        except CRCValidationError:
            scan.damaged.append(f"the chunk at byte {position} (its data fails its CRC check)")
            records = []
        except _BROKEN as exc:
            scan.damaged.append(f"a record at byte {position} ({type(exc).__name__})")
            records = []
        for record in records:
            scan.take(record)
        scan.bytes_read = position = end
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):  # the data section is whole (the summary is only an index)
            scan.complete = True
            return scan


def _scan_cut_chunk(stream, scan: _Scan) -> None:
    """Take the complete records of an uncompressed chunk that the file cuts short at ``scan.bytes_read``.

    StreamReader drops such a chunk whole; the chunk's own reader returns the part of its data
    the file still holds, whose records StreamReader then reads up to the first incomplete one.
    """
    stream.seek(scan.bytes_read)
    head = ReadDataStream(stream)
    try:
        if head.read1() != Opcode.CHUNK:
            return
        head.read8()  # the record length
        chunk = Chunk.read(head)
    except _BROKEN:
        return
    if chunk.compression:
        return  # a compressed chunk cut short cannot be decompressed
    data_start = stream.tell() - len(chunk.data)
    scan.bytes_read = data_start
    records = io.BytesIO(chunk.data)
    try:
        for record in StreamReader(records, skip_magic=True).records:
            scan.take(record)
            scan.bytes_read = data_start + records.tell()
    except _BROKEN:
        pass


def _bag_from_scan(mcap_path: Path, folder: Path | None, scan: _Scan) -> Bag:
    counts: dict[int, int] = {channel_id: 0 for channel_id in scan.channels}
    salvaged = []
    for message in scan.messages:
        channel = scan.channels.get(message.channel_id)
        if channel is None:
            continue  # a message whose channel record was lost: it cannot be named
        counts[channel.id] += 1
        salvaged.append((message.log_time, message.publish_time, channel.topic, message.data, message.sequence))
    salvaged.sort(key=lambda item: item[0])
    topics = {}
    for channel in scan.channels.values():
        schema = scan.schemas.get(channel.schema_id)
        topics[channel.topic] = TopicInfo(
            name=channel.topic,
            type_name=schema.name if schema else "",
            message_count=counts[channel.id],
            offered_qos_profiles=channel.metadata.get("offered_qos_profiles", ""),
            type_hash=channel.metadata.get("topic_type_hash", ""),
            schema_data=schema.data if schema else b"",
        )
    truncation = None
    if not scan.complete or scan.damaged:
        truncation = Truncation(
            file_size=scan.file_size,
            bytes_read=scan.bytes_read,
            message_count=len(salvaged),
            topic_counts={topic: info.message_count for topic, info in topics.items()},
            damaged=tuple(scan.damaged),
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
        loaded = _load_yaml(text)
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
        for record in _raw_records(bag, wanted):
            yield BagMessage(record.topic, types[record.topic], record.log_time_ns, record.publish_time_ns, record.data)
        return

    from rclpy.serialization import deserialize_message  # noqa: PLC0415 (decoding alone loads the middleware)

    classes = {topic: message_class(types[topic]) for topic in (wanted or types) if bag.topics[topic].message_count}
    for record in _raw_records(bag, wanted):
        message = deserialize_message(record.data, classes[record.topic])
        yield BagMessage(record.topic, types[record.topic], record.log_time_ns, record.publish_time_ns, message)


def raw_records(bag: Bag, topics: Iterable[str] | None = None) -> Iterator[RawRecord]:
    """The stored messages of ``topics`` (all if None) in log-time order, undecoded, with their
    sequence numbers (a truncated bag opened with ``allow_truncated``: what could be read)."""
    wanted = None if topics is None else list(topics)
    if wanted is not None:
        require_topics(bag, wanted)
    yield from _raw_records(bag, wanted)


def _raw_records(bag: Bag, topics: list[str] | None) -> Iterator[RawRecord]:
    if bag._salvaged is not None:
        selected = None if topics is None else set(topics)
        for log_time, publish_time, topic, data, sequence in bag._salvaged:
            if selected is None or topic in selected:
                yield RawRecord(topic, log_time, publish_time, sequence, data)
        return
    with open(bag.path, "rb") as stream:
        messages = make_reader(stream, validate_crcs=True).iter_messages(topics=topics, log_time_order=True)
        try:
            for _, channel, message in messages:
                yield RawRecord(channel.topic, message.log_time, message.publish_time, message.sequence, message.data)
        except _BROKEN as exc:  # changed since it was opened (every chunk was checked then)
            raise BagError(
                f"{bag.path} is damaged: reading its messages failed ({type(exc).__name__}: {exc})"
            ) from None
