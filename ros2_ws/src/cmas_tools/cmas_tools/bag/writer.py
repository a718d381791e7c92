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

Chunks are uncompressed by default (rosbag2's default) and finished at least every
``flush_interval_s`` seconds, so a killed recorder leaves a file whose complete chunks a reader
can still recover (:mod:`cmas_tools.bag.reader` does).

Why this writer (issue 10): rosbags 0.11.9's ``rosbags.rosbag2.Writer`` (MCAP plugin) was tried on
the same recorded sequence. Its public API writes ``publish_time`` equal to ``log_time`` (one
timestamp per ``write``; the replay check and run metrics need the send time), sequence 0, no
``topic_type_hash`` channel metadata, and 1 MiB chunks with no flush: killed after 6 s at 79 kB/s
its file was 0 bytes, where this writer lost only the last 0.6 s. It also hard-codes
``ros_distro: rosbags`` and does not fsync. Getting the first four back means subclassing its
private ``storage_mcap.McapWriter`` and encoding MCAP message and channel records by hand: 113
code lines of glue against 186 here (blank and docstring lines excluded), on internals that are
not its API, with ``ros_distro`` still wrong unless ``Writer.close`` is rewritten too. This writer
uses only the public API of ``mcap``, which :mod:`cmas_tools.bag.reader` needs anyway; rosbags
stays an independent reader in the tests.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from cmas_common.atomic import write_text_atomic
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


class BagWriter:
    """One rosbag2-style MCAP bag folder, written message by message.

    ``BagWriter(folder)`` creates ``folder`` (refusing a non-empty existing one) and starts
    ``folder/<folder name>_0.mcap``. Register each topic with :meth:`add_topic`, then
    :meth:`write` its serialized messages; :meth:`close` (idempotent; also on leaving a ``with``
    block) finalizes the file and writes ``metadata.yaml``.
    """

    def __init__(
        self,
        folder: Path | str,
        *,
        chunk_size: int = 1024 * 1024,
        flush_interval_s: float = 1.0,
        compression: str = "none",
        ros_distro: str | None = None,
    ):
        self.folder = Path(folder)
        if self.folder.exists():
            if not self.folder.is_dir():
                raise FileExistsError(f"bag output {self.folder} exists and is not a folder")
            if any(self.folder.iterdir()):
                raise FileExistsError(f"bag folder {self.folder} exists and is not empty; choose a new output")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}, not {compression!r}")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.folder / f"{self.folder.resolve().name}_0.mcap"
        self.ros_distro = ros_distro or os.environ.get("ROS_DISTRO") or "jazzy"
        self.flush_interval_s = flush_interval_s
        self._stream = open(self.mcap_path, "wb")
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
        )
        self._writer.start(profile="ros2", library="cmas_tools.bag.writer (mcap python)")
        self._schema_ids: dict[str, int] = {}
        self._topics: dict[str, dict] = {}  # name -> {channel_id, type, qos, hash}
        self._counts: dict[str, int] = {}
        self._first_log_ns: int | None = None
        self._last_log_ns: int | None = None
        self._last_flush = time.monotonic()
        self._closed = False

    # -- topics and messages ---------------------------------------------------------------

    def add_topic(self, name: str, type_name: str, offered_qos_yaml: str, type_hash: str) -> None:
        """Register topic ``name`` of ``type_name`` (``pkg/msg/Type``); a repeat with the same type is a no-op."""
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
            schema_id = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=full_definition(type_name).encode("utf-8")
            )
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
        if self._first_log_ns is None or log_time_ns < self._first_log_ns:
            self._first_log_ns = log_time_ns
        if self._last_log_ns is None or log_time_ns > self._last_log_ns:
            self._last_log_ns = log_time_ns
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Finish the chunk in progress and push it to the file (what survives a kill)."""
        if self._closed:
            return
        self._writer.flush()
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
        start = self._first_log_ns or 0
        duration = (self._last_log_ns - start) if self._last_log_ns is not None else 0
        total = sum(self._counts.values())
        relative = self.mcap_path.name
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": name,
                        "type": entry["type"],
                        "serialization_format": SERIALIZATION_FORMAT,
                        "offered_qos_profiles": yaml.safe_load(entry["qos"]) or [],
                        "type_description_hash": entry["hash"],
                    },
                    "message_count": self._counts[name],
                }
                for name, entry in self._topics.items()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [relative],
            "files": [
                {
                    "path": relative,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": total,
                }
            ],
            "custom_data": {},
            "ros_distro": self.ros_distro,
        }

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
        write_text_atomic(self.folder / METADATA_FILE, dump_yaml({"rosbag2_bagfile_information": metadata}))

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"bag {self.mcap_path} is closed")

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
