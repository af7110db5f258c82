"""MCAP files of JSON messages, laid out in bulk: a drop-in for ``mcap.writer.Writer`` that is fast.

mcap.writer.Writer spends ~4 µs of Python per message (a record object, many small writes):
60 000 messages take ~300 ms. :func:`encode_mcap` lays out the same records in bulk — one
``struct.pack`` per message, message indexes from numpy — and uses ``mcap.records`` for every
other record. The test suite checks that its bytes equal ``mcap.writer.Writer``'s for the same
contents. It knows nothing of rafnn's runs: :class:`LogContents` is plain topics and payloads.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import IO, TYPE_CHECKING

import lz4.frame
import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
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

if TYPE_CHECKING:
    pass

CHUNK_SIZE = 4 * 1024 * 1024  # [bytes] uncompressed, before a chunk is closed
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"


@dataclass(frozen=True)
class TopicContents:
    """One channel to write: topic, schema (name, JSON Schema bytes) and one payload per sample."""

    topic: str
    schema_name: str
    schema: bytes
    payloads: list[bytes]


@dataclass(frozen=True)
class LogContents:
    """Everything one file holds, before it is laid out as MCAP bytes.

    ``log_time`` [ns] per sample (every topic has one message per sample), ``topics`` in channel
    id order, one metadata record (``metadata_name``: ``metadata``) and one attachment
    (``attachment_name``, ``attachment_media_type``: ``attachment``).
    """

    log_time: list[int]
    topics: tuple[TopicContents, ...]
    metadata_name: str
    metadata: dict[str, str]
    attachment_name: str
    attachment_media_type: str
    attachment: bytes
    library: str


#
# mcap.writer.Writer spends ~4 µs of Python per message (a record object, many small writes):
# 60 000 messages take ~300 ms. encode_mcap lays out the same records in bulk — one struct.pack
# per message, message indexes from numpy — and uses mcap.records for every other record. The
# test suite checks that its bytes equal mcap.writer.Writer's for the same contents.

_MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish time
_MESSAGE_FIELDS_SIZE = 2 + 4 + 8 + 8
_MESSAGE_INDEX_HEADER = struct.Struct("<BQHI")  # opcode, record length, channel, records length
_CHUNK_COMPRESSION = "lz4"


class _OpenChunk:
    """The records of the chunk being filled, and its message index (channel → times, offsets)."""

    def __init__(self, prefix: bytes = b"") -> None:
        self.parts: list[bytes] = [prefix] if prefix else []
        self.size = len(prefix)
        self.index: dict[int, tuple[list[int], list[int]]] = {}
        self.message_count = 0

    def add_message(self, channel_id: int, sequence: int, time: int, payload: bytes) -> None:
        times, offsets = self.index.setdefault(channel_id, ([], []))
        times.append(time)
        offsets.append(self.size)
        self.parts.append(
            _MESSAGE_HEADER.pack(Opcode.MESSAGE, _MESSAGE_FIELDS_SIZE + len(payload), channel_id, sequence, time, time)
        )
        self.parts.append(payload)
        self.size += _MESSAGE_HEADER.size + len(payload)
        self.message_count += 1


class _McapLayout:
    """Writes the records of one MCAP file in order, keeping offsets, indexes and CRCs."""

    def __init__(self, stream: IO[bytes]) -> None:
        self._stream = stream
        self._offset = 0
        self._data_crc = 0
        self.chunk_indexes: list[ChunkIndex] = []
        self.attachment_indexes: list[AttachmentIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []

    def emit(self, data: bytes) -> int:
        """Append ``data`` to the data section; returns its offset."""
        start = self._offset
        self._stream.write(data)
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._offset += len(data)
        return start

    def emit_record(self, record: McapRecord) -> tuple[int, int]:
        """Append one record; returns (offset, length)."""
        data = record_bytes(record)
        return self.emit(data), len(data)

    def chunk(self, chunk: _OpenChunk) -> None:
        data = b"".join(chunk.parts)
        compressed = lz4.frame.compress(data)
        times = [time for channel_times, _ in chunk.index.values() for time in channel_times]
        start_time, end_time = min(times), max(times)
        record = Chunk(_CHUNK_COMPRESSION, compressed, end_time, start_time, zlib.crc32(data), len(data))
        chunk_offset, chunk_length = self.emit_record(record)
        index_offsets: dict[int, int] = {}
        index_parts: list[bytes] = []
        index_length = 0
        for channel_id, (channel_times, offsets) in chunk.index.items():
            body = np.column_stack((channel_times, offsets)).astype("<u8").tobytes()
            index_record = (
                _MESSAGE_INDEX_HEADER.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(body), channel_id, len(body)) + body
            )
            index_offsets[channel_id] = self._offset + index_length
            index_parts.append(index_record)
            index_length += len(index_record)
        self.emit(b"".join(index_parts))
        self.chunk_indexes.append(
            ChunkIndex(
                chunk_length=chunk_length,
                chunk_start_offset=chunk_offset,
                compression=_CHUNK_COMPRESSION,
                compressed_size=len(compressed),
                message_end_time=end_time,
                message_index_length=index_length,
                message_index_offsets=index_offsets,
                message_start_time=start_time,
                uncompressed_size=len(data),
            )
        )

    def metadata(self, name: str, values: dict[str, str]) -> None:
        offset, length = self.emit_record(Metadata(name=name, metadata=values))
        self.metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def attachment(self, name: str, media_type: str, data: bytes) -> None:
        offset, length = self.emit_record(
            Attachment(create_time=0, log_time=0, name=name, media_type=media_type, data=data)
        )
        self.attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=length,
                create_time=0,
                log_time=0,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )

    def finish(self, schemas: Sequence[Schema], channels: Sequence[Channel], statistics: Statistics) -> None:
        """Data end, the summary (schemas, channels, statistics, indexes, offsets), footer, magic."""
        self.emit_record(DataEnd(self._data_crc))
        summary_start = self._offset
        groups: list[tuple[int, Sequence[McapRecord]]] = [
            (Opcode.SCHEMA, schemas),
            (Opcode.CHANNEL, channels),
            (Opcode.STATISTICS, [statistics]),
            (Opcode.CHUNK_INDEX, self.chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self.attachment_indexes),
            (Opcode.METADATA_INDEX, self.metadata_indexes),
        ]
        summary = bytearray()
        offsets: list[SummaryOffset] = []
        for opcode, records in groups:
            group = b"".join(record_bytes(record) for record in records)
            offsets.append(
                SummaryOffset(group_opcode=opcode, group_start=summary_start + len(summary), group_length=len(group))
            )
            summary += group
        summary_offset_start = summary_start + len(summary)
        summary += b"".join(record_bytes(offset) for offset in offsets)
        footer_fields = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        summary_crc = zlib.crc32(footer_fields, zlib.crc32(summary))
        self._stream.write(bytes(summary))
        self._stream.write(record_bytes(Footer(summary_start, summary_offset_start, summary_crc)))
        self._stream.write(_MAGIC)


def record_bytes(record: McapRecord) -> bytes:
    """The serialised form of one MCAP record."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def encode_mcap(stream: IO[bytes], contents: LogContents, chunk_size: int = CHUNK_SIZE) -> None:
    """Lay ``contents`` out as one MCAP file on ``stream``: LZ4 chunks of ~``chunk_size`` bytes.

    Messages are written sample by sample (all topics of sample k, then k + 1), so the file is in
    log-time order; schemas and channels open the first chunk and are repeated in the summary.
    The metadata record and the columnar attachment follow the chunks.
    """
    schemas = [
        Schema(id=i, name=t.schema_name, encoding=SCHEMA_ENCODING, data=t.schema)
        for i, t in enumerate(contents.topics, 1)
    ]
    channels = [
        Channel(id=i, topic=t.topic, message_encoding=MESSAGE_ENCODING, schema_id=i, metadata={})
        for i, t in enumerate(contents.topics, 1)
    ]
    layout = _McapLayout(stream)
    layout.emit(_MAGIC)
    layout.emit_record(Header(profile="", library=contents.library))
    chunk = _OpenChunk(b"".join(record_bytes(r) for pair in zip(schemas, channels, strict=True) for r in pair))
    streams = [(channel.id, topic.payloads) for channel, topic in zip(channels, contents.topics, strict=True)]
    for sequence, time in enumerate(contents.log_time):
        for channel_id, payloads in streams:
            chunk.add_message(channel_id, sequence, time, payloads[sequence])
            if chunk.size > chunk_size:
                layout.chunk(chunk)
                chunk = _OpenChunk()
    if chunk.message_count:
        layout.chunk(chunk)
    layout.metadata(contents.metadata_name, contents.metadata)
    layout.attachment(contents.attachment_name, contents.attachment_media_type, contents.attachment)
    layout.finish(schemas, channels, _statistics(contents, schemas, channels, len(layout.chunk_indexes)))


def _statistics(
    contents: LogContents, schemas: Sequence[Schema], channels: Sequence[Channel], chunk_count: int
) -> Statistics:
    samples = len(contents.log_time)
    return Statistics(
        attachment_count=1,
        channel_count=len(channels),
        channel_message_counts={channel.id: samples for channel in channels} if samples else {},
        chunk_count=chunk_count,
        message_count=samples * len(channels),
        message_end_time=max(contents.log_time, default=0),
        message_start_time=min(contents.log_time, default=0),
        metadata_count=1,
        schema_count=len(schemas),
    )
