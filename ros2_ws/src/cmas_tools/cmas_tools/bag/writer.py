"""Write rosbag2-style MCAP bags (no rclpy): a bag folder with ``<name>_0.mcap`` and ``metadata.yaml``.

What ``ros2 bag info/play`` and Foxglove expect, as rosbag2_storage_mcap (Jazzy) writes it:

- header profile ``ros2``; one schema per type, named ``pkg/msg/Type``, encoding ``ros2msg``, data
  the full definition (:func:`cmas_tools.bag.msg_definitions.full_definition`);
- one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (YAML list of
  the publishers' QoS, policies by name) and ``topic_type_hash`` (``RIHS01_...``);
- messages with ``log_time`` = receive time and ``publish_time`` = send time (ns);
- on close, a Metadata record ``rosbag2`` with key ``serialized_metadata`` (the bag metadata,
  version 9, without the ``rosbag2_bagfile_information`` wrapper) and the summary section
  (schemas, channels, statistics, chunk and metadata indexes); then ``metadata.yaml`` (with the
  wrapper) beside the ``.mcap``, written atomically.

Chunks are uncompressed by default (rosbag2's default). This writer, not the ``mcap`` library,
decides where a chunk ends: once its messages reach ``chunk_size`` bytes, at the first
:meth:`BagWriter.write` ``flush_interval_s`` after the last flush, and on every explicit
:meth:`BagWriter.flush` (the recorder's discovery timer calls it twice a second). Each finished
chunk, with its message indexes, is handed to the operating system at once (the library alone
ends a chunk by size without flushing its stream, which can leave the chunk's tail in the
process's buffer). So the file on disk always ends at a complete chunk but for the one being
written, and a SIGKILLed recorder loses at most the chunk in progress: what arrived since the
last flush. ``cmas bag reindex`` (:mod:`cmas_tools.bag.reindex`) turns such a file back into a
complete bag.

Why this writer: rosbags 0.11.9's ``rosbags.rosbag2.Writer`` (MCAP plugin) was tried on
the same recorded sequence. Its public API writes ``publish_time`` equal to ``log_time`` (one
timestamp per ``write``; the replay check and run metrics need the send time), sequence 0, no
``topic_type_hash`` channel metadata, and 1 MiB chunks with no flush: killed after 6 s at 79 kB/s
its file was 0 bytes, where this writer lost only the last 0.6 s. It also hard-codes
``ros_distro: rosbags`` and does not fsync. Getting the first four back means subclassing its
private ``storage_mcap.McapWriter`` and encoding MCAP message and channel records by hand: 113
code lines of glue against 186 here (blank and docstring lines excluded), on internals that are
not its API, with ``ros_distro`` still wrong unless ``Writer.close`` is rewritten too. This writer
builds on ``mcap``, which :mod:`cmas_tools.bag.reader` needs anyway; rosbags stays an independent
reader in the tests.

The records themselves are written by :class:`cmas_tools.bag.mcap_file.McapFile`: the file
``mcap.writer.Writer`` writes, byte for byte (tested), with far less Python per message (the
recorder writes every message of a run: docs/benchmarks.md, "The changes of 2026-12-22"). A
compressed bag, and
``CMAS_SLOW_PATHS=recorder-wire``, take the library's ``Writer`` instead.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import yaml
from mcap.writer import CompressionType, Writer

from cmas_common.atomic import write_text_atomic
from cmas_common.slow_paths import slow_path
from cmas_tools.bag.mcap_file import McapFile
from cmas_tools.bag.msg_definitions import full_definition, split_type_name

METADATA_VERSION = 9
METADATA_FILE = "metadata.yaml"
SERIALIZATION_FORMAT = "cdr"

#: The keys of one offered QoS profile, in the order rosbag2 writes them.
QOS_KEYS = (
    "history",
    "depth",
    "reliability",
    "durability",
    "deadline",
    "lifespan",
    "liveliness",
    "liveliness_lease_duration",
    "avoid_ros_namespace_conventions",
)

_COMPRESSION = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}

#: bytes of an MCAP Message record besides its data (opcode, length, channel id, sequence, two times)
MESSAGE_RECORD_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8
_NEVER = 2**62  # the mcap library's own chunk size: it must never end a chunk by itself


class _BlockDumper(yaml.SafeDumper):
    """Block-style YAML with sequences indented under their key, as yaml-cpp emits them."""

    def increase_indent(self, flow=False, indentless=False):
        return super().increase_indent(flow, False)

    def ignore_aliases(self, data):
        return True


def dump_yaml(data) -> str:
    """YAML text in the layout rosbag2 uses (block style, keys in the given order)."""
    return yaml.dump(data, Dumper=_BlockDumper, sort_keys=False, default_flow_style=False, allow_unicode=True)


def offered_qos_yaml(profiles: Sequence[Mapping]) -> str:
    """The ``offered_qos_profiles`` text for a list of QoS dicts with the keys :data:`QOS_KEYS`.

    Policies are names (``keep_last``, ``reliable``, ``transient_local``, ``automatic``, ...);
    durations are ``{sec, nsec}`` dicts. An empty list gives ``"[]"``.
    """
    ordered = []
    for index, profile in enumerate(profiles):
        missing = [key for key in QOS_KEYS if key not in profile]
        if missing:
            raise ValueError(f"offered QoS profile {index} lacks {', '.join(missing)}")
        ordered.append({key: profile[key] for key in QOS_KEYS})
    return dump_yaml(ordered).rstrip("\n") if ordered else "[]"


class TopicEntry(NamedTuple):
    """One topic of the bag metadata: name, ``pkg/msg/Type``, offered QoS (YAML text), type hash, count."""

    name: str
    type_name: str
    offered_qos_yaml: str
    type_hash: str
    message_count: int


def bag_metadata(
    file_name: str,
    topics: Sequence[TopicEntry],
    first_log_ns: int | None,
    last_log_ns: int | None,
    ros_distro: str,
    custom_data: Mapping[str, str] | None = None,
) -> dict:
    """The rosbag2 bag metadata (version 9) of a one-file bag, without the
    ``rosbag2_bagfile_information`` wrapper (as the ``rosbag2`` MCAP record holds it)."""
    start = first_log_ns or 0
    duration = (last_log_ns - start) if last_log_ns is not None else 0
    total = sum(topic.message_count for topic in topics)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": topic.name,
                    "type": topic.type_name,
                    "serialization_format": SERIALIZATION_FORMAT,
                    "offered_qos_profiles": yaml.safe_load(topic.offered_qos_yaml) or [],
                    "type_description_hash": topic.type_hash,
                },
                "message_count": topic.message_count,
            }
            for topic in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": total,
            }
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ros_distro,
    }


def metadata_yaml(metadata: Mapping) -> str:
    """The text of ``metadata.yaml`` for bag metadata as :func:`bag_metadata` returns it."""
    return dump_yaml({"rosbag2_bagfile_information": dict(metadata)})


class BagWriter:
    """One rosbag2-style MCAP bag folder, written message by message.

    ``BagWriter(folder)`` creates ``folder`` (refusing a non-empty existing one) and starts
    ``folder/<file_name>`` (default ``<folder name>_0.mcap``). Register each topic with
    :meth:`add_topic`, then :meth:`write` its serialized messages; :meth:`close` (idempotent;
    also on leaving a ``with`` block) finalizes the file and writes ``metadata.yaml``.
    ``custom_data`` goes into the bag metadata's ``custom_data`` (strings).
    """

    def __init__(
        self,
        folder: Path | str,
        *,
        chunk_size: int = 1024 * 1024,
        flush_interval_s: float = 1.0,
        compression: str = "none",
        ros_distro: str | None = None,
        file_name: str | None = None,
        custom_data: Mapping[str, str] | None = None,
    ):
        self.folder = Path(folder)
        if self.folder.exists():
            if not self.folder.is_dir():
                raise FileExistsError(f"bag output {self.folder} exists and is not a folder")
            if any(self.folder.iterdir()):
                raise FileExistsError(f"bag folder {self.folder} exists and is not empty; choose a new output")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}, not {compression!r}")
        if file_name is not None and (Path(file_name).name != file_name or not file_name.endswith(".mcap")):
            raise ValueError(f"file_name must be a plain '<name>.mcap', not {file_name!r}")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.folder / (file_name or f"{self.folder.resolve().name}_0.mcap")
        self.ros_distro = ros_distro or os.environ.get("ROS_DISTRO") or "jazzy"
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.flush_interval_s = flush_interval_s
        self.chunk_size = chunk_size
        self._chunk_bytes = 0  # message bytes in the chunk being built
        self._stream = open(self.mcap_path, "wb")
        self._writer: Writer | McapFile
        if slow_path("recorder-wire") or compression != "none":
            self._writer = Writer(self._stream, chunk_size=_NEVER, compression=_COMPRESSION[compression])
        else:
            self._writer = McapFile(self._stream)
        self._writer.start(profile="ros2", library="cmas_tools.bag.writer (mcap python)")
        self._schema_ids: dict[str, int] = {}
        self._topics: dict[str, dict] = {}  # name -> {channel_id, type, qos, hash}
        self._counts: dict[str, int] = {}
        self._first_log_ns: int | None = None
        self._last_log_ns: int | None = None
        self._last_flush = time.monotonic()
        self._closed = False

    # -- topics and messages ---------------------------------------------------------------

    def add_topic(
        self, name: str, type_name: str, offered_qos_yaml: str, type_hash: str, schema_data: bytes | None = None
    ) -> None:
        """Register topic ``name`` of ``type_name`` (``pkg/msg/Type``); a repeat with the same type is a no-op.

        The type's schema is its installed full definition, or ``schema_data`` if given (the
        definition a bag already holds, when copying one)."""
        self._check_open()
        if name in self._topics:
            known = self._topics[name]["type"]
            if known != type_name:
                raise ValueError(f"topic {name} is already in the bag as {known}, not {type_name}")
            return
        package, message = split_type_name(type_name)
        type_name = f"{package}/msg/{message}"
        schema_id = self._schema_ids.get(type_name)
        if schema_id is None:
            data = schema_data if schema_data is not None else full_definition(type_name).encode("utf-8")
            schema_id = self._writer.register_schema(name=type_name, encoding="ros2msg", data=data)
            self._schema_ids[type_name] = schema_id
        channel_id = self._writer.register_channel(
            topic=name,
            message_encoding=SERIALIZATION_FORMAT,
            schema_id=schema_id,
            metadata={"offered_qos_profiles": offered_qos_yaml, "topic_type_hash": type_hash},
        )
        self._topics[name] = {"channel_id": channel_id, "type": type_name, "qos": offered_qos_yaml, "hash": type_hash}
        self._counts[name] = 0

    def write(self, topic: str, cdr_bytes: bytes, log_time_ns: int, publish_time_ns: int, *, sequence: int = 0) -> None:
        """Append one serialized message of a registered ``topic``."""
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise KeyError(f"topic {topic} was not added to the bag (call add_topic first)")
        self._writer.add_message(
            channel_id=entry["channel_id"],
            log_time=log_time_ns,
            data=cdr_bytes,
            publish_time=publish_time_ns,
            sequence=sequence & 0xFFFFFFFF,
        )
        self._counts[topic] += 1
        self._chunk_bytes += len(cdr_bytes) + MESSAGE_RECORD_OVERHEAD
        if self._first_log_ns is None or log_time_ns < self._first_log_ns:
            self._first_log_ns = log_time_ns
        if self._last_log_ns is None or log_time_ns > self._last_log_ns:
            self._last_log_ns = log_time_ns
        if self._chunk_bytes >= self.chunk_size or time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Finish the chunk in progress and hand it, with its indexes, to the operating system
        (what survives a kill of this process)."""
        if self._closed:
            return
        self._writer.flush()  # ends the chunk, writes it and its message indexes, flushes the stream
        self._chunk_bytes = 0
        self._last_flush = time.monotonic()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return dict(self._counts)

    @property
    def closed(self) -> bool:
        return self._closed

    # -- finalization ----------------------------------------------------------------------

    def bag_metadata(self) -> dict:
        """The rosbag2 bag metadata (version 9) for what has been written so far."""
        topics = [
            TopicEntry(name, entry["type"], entry["qos"], entry["hash"], self._counts[name])
            for name, entry in self._topics.items()
        ]
        return bag_metadata(
            self.mcap_path.name, topics, self._first_log_ns, self._last_log_ns, self.ros_distro, self.custom_data
        )

    def close(self) -> None:
        """Finalize the ``.mcap`` (metadata record, summary) and write ``metadata.yaml``. Idempotent."""
        if self._closed:
            return
        self._closed = True
        metadata = self.bag_metadata()
        try:
            self._writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(metadata)})
            self._writer.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
        finally:
            self._stream.close()
        write_text_atomic(self.folder / METADATA_FILE, metadata_yaml(metadata))

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"bag {self.mcap_path} is closed")

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
