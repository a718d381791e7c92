"""An MCAP file written with the least Python per message: the record stream of a bag (no rclpy).

:class:`McapFile` writes what ``mcap.writer.Writer`` (mcap 1.6) writes, record for record, with the
same options :class:`cmas_tools.bag.writer.BagWriter` gives it: chunked and uncompressed (a
compressed bag is the library's to write), every index, the schemas
and channels inside the chunks and repeated in the summary, statistics, summary offsets, chunk and
summary CRCs, no data-section CRC. Only the hot path differs: a message is one ``struct`` header
and its bytes appended to the chunk buffer, and its index entry two integers appended to an
``array``, where the library builds a ``Message`` and writes it field by field through a
``BytesIO`` (about 20 Python calls a message). The records that are written once a chunk or once a
file are the library's own classes (``mcap.records``), so their layout is the library's.

The library's ``Writer`` stays the way back (``CMAS_SLOW_PATHS=recorder-wire``) and the reference
of ``tests/tools/test_mcap_file.py``, which compares the two files byte for byte.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from collections.abc import Sequence
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
#: a Message record's header: opcode, record length, channel id, sequence, log time, publish time
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
#: a Chunk record's head: opcode, record length, start and end times, uncompressed size and CRC,
#: the compression name's length (0: none; then the records' length and the records)
_CHUNK = struct.Struct("<BQQQQII")
_CHUNK_FIELDS = 8 + 8 + 8 + 4 + 4 + 8
_LENGTH = struct.Struct("<Q")
#: a MessageIndex record's header: opcode, record length, channel id, length of its entries
_MESSAGE_INDEX = struct.Struct("<BQHI")
_NO_TIME = 2**64
#: the opcodes as plain ints: an ``Opcode`` member costs an enum lookup at every use
_MESSAGE_OPCODE = int(Opcode.MESSAGE)
_MESSAGE_INDEX_OPCODE = int(Opcode.MESSAGE_INDEX)
_CHUNK_OPCODE = int(Opcode.CHUNK)


class McapFile:
    """A chunked MCAP file on ``stream``: :meth:`start`, register schemas and channels, add
    messages, :meth:`flush` to end a chunk, :meth:`add_metadata`, :meth:`finish`."""

    def __init__(self, stream: IO[bytes]):
        if sys.byteorder != "little":  # the index entries are written as the machine's integers
            raise RuntimeError(
                "McapFile writes little-endian integers from arrays: big-endian machines are not supported"
            )
        self._stream = stream
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}  # channel id -> messages, in the order of their first message
        self._chunk = bytearray()
        self._index: dict[int, array] = {}  # channel id -> log time, offset, log time, offset, ...
        self._chunk_messages = 0
        self._chunk_start, self._chunk_end = _NO_TIME, 0
        self._start, self._end = _NO_TIME, 0
        self._metadata_count = 0

    # -- the records -----------------------------------------------------------------------

    def start(self, profile: str, library: str) -> None:
        self._stream.write(MAGIC)
        self._write_record(Header(profile, library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._chunk += _record_bytes(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=metadata,
        )
        self._channels.append(channel)
        self._chunk += _record_bytes(channel)
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """Append one message to the chunk in progress (``sequence`` taken modulo 2^32)."""
        chunk = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = array("Q")
        index.append(log_time)
        index.append(len(chunk))
        chunk += _MESSAGE.pack(
            _MESSAGE_OPCODE, _MESSAGE_FIELDS + len(data), channel_id, sequence & 0xFFFFFFFF, log_time, publish_time
        )
        chunk += data
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        self._chunk_messages += 1
        if log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time

    def flush(self) -> None:
        """End the chunk in progress (if it holds a message), write it and its message indexes,
        and flush the stream."""
        self._end_chunk()
        self._stream.flush()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record, written at once (as the library does: the chunk in progress stays open)."""
        offset = self._stream.tell()
        length = self._write_record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
        self._metadata_count += 1

    def finish(self) -> None:
        """The last chunk, the data end, the summary and the footer (the stream stays open)."""
        self._end_chunk()
        self._write_record(DataEnd(0))
        self._write_summary()

    # -- inside ----------------------------------------------------------------------------

    def _write_record(self, record) -> int:
        data = _record_bytes(record)
        self._stream.write(data)
        return len(data)

    def _end_chunk(self) -> None:
        if self._chunk_messages == 0:
            return
        data = self._chunk  # uncompressed, as rosbag2 writes by default: no compression name
        # the Chunk record (as mcap.records.Chunk writes it), its records written from the buffer itself
        head = _CHUNK.pack(
            _CHUNK_OPCODE, _CHUNK_FIELDS + len(data), self._chunk_start, self._chunk_end, len(data), zlib.crc32(data), 0
        )
        chunk_offset = self._stream.tell()
        self._stream.write(head + _LENGTH.pack(len(data)))
        self._stream.write(data)
        chunk_length = len(head) + _LENGTH.size + len(data)
        indexes_offset = chunk_offset + chunk_length
        offsets, records = {}, bytearray()
        for channel_id, entries in self._index.items():
            offsets[channel_id] = indexes_offset + len(records)
            entry_bytes = entries.tobytes()
            records += _MESSAGE_INDEX.pack(
                _MESSAGE_INDEX_OPCODE, 2 + 4 + len(entry_bytes), channel_id, len(entry_bytes)
            )
            records += entry_bytes
        self._stream.write(records)
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=self._chunk_start,
                message_end_time=self._chunk_end,
                chunk_start_offset=chunk_offset,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=len(records),
                compression="",
                compressed_size=len(data),
                uncompressed_size=len(data),
            )
        )
        self._start, self._end = min(self._start, self._chunk_start), max(self._end, self._chunk_end)
        self._chunk = bytearray()
        self._index = {}
        self._chunk_messages = 0
        self._chunk_start, self._chunk_end = _NO_TIME, 0

    def _statistics(self) -> Statistics:
        total = sum(self._counts.values())
        return Statistics(
            attachment_count=0,
            channel_count=len(self._channels),
            channel_message_counts=dict(self._counts),
            chunk_count=len(self._chunk_indexes),
            message_count=total,
            metadata_count=self._metadata_count,
            message_start_time=self._start if total else 0,
            message_end_time=self._end if total else 0,
            schema_count=len(self._schemas),
        )

    def _write_summary(self) -> None:
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets = []
        groups: list[tuple[Opcode, Sequence[McapRecord]]] = [
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [self._statistics()]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        for opcode, records in groups:
            group_start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(opcode, summary_start + group_start, summary.count - group_start))
        offsets_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offsets_start)
        self._stream.write(data)
        self._write_record(Footer(summary_start, offsets_start, zlib.crc32(footer_head, zlib.crc32(data))))
        self._stream.write(MAGIC)


def _record_bytes(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()
