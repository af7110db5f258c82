"""MCAP files written as a stream, fast: a drop-in for ``mcap.writer.Writer`` with bounded memory.

mcap.writer.Writer spends ~4 µs of Python per message (a record object, many small writes).
:class:`McapStream` lays out the same records with numpy (the message headers of many messages
as one array; :meth:`McapStream.add_message_records` takes records a caller laid out itself) and
message indexes from numpy, and uses ``mcap.records`` for every other record. Only the chunk being
filled (~``chunk_size`` bytes) and the summary's indexes are held in memory, so a file of any
length is written in bounded memory. The test suite checks that its bytes equal
``mcap.writer.Writer``'s for the same calls. It knows nothing of rafnn's runs.

Compression runs on a worker thread (zstd releases the GIL, so the caller builds
the next messages meanwhile): a closed chunk (or an attachment whose data is still being made,
:meth:`McapStream.submit`) waits in a queue, and records leave the queue strictly in the order
they were added, so the bytes are those of a serial writer. At most :data:`PENDING` records wait.
"""

from __future__ import annotations

import struct
import threading
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import IO, Any, Literal, cast

import lz4.frame
import numpy as np
import zstandard
from isal.isal_zlib import crc32  # zlib's CRC-32 (MCAP's), ~15x faster (carry-less multiply)
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    AttachmentIndex,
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

_Bytes = bytes | bytearray | memoryview | np.ndarray  # records: anything with the buffer protocol (uint8)
CHUNK_SIZE = 4 * 1024 * 1024  # [bytes] uncompressed, before a chunk is closed
_CHUNK_SLACK = 64 * 1024  # [bytes] a chunk's buffer beyond CHUNK_SIZE (it grows for a larger last message)
WORKERS = 1  # compression thread beside the caller (2 cores: one builds messages, one compresses)
PENDING = 2  # records waiting for their compression at most (bounds the memory held)
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
COMPRESSIONS = ("zstd", "lz4", "")

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_FIELDS_SIZE = 2 + 4 + 8 + 8
_MESSAGE_INDEX_HEADER = struct.Struct("<BQHI")  # opcode, record length, channel, records length


@dataclass(frozen=True)
class ChannelDefinition:
    """One channel to write: topic, its schema (name, encoding, bytes) and message encoding."""

    topic: str
    schema_name: str
    schema: bytes
    schema_encoding: str = SCHEMA_ENCODING
    message_encoding: str = MESSAGE_ENCODING


class _OpenChunk:
    """The records of the chunk being filled (copied into one buffer, so the caller's payload
    objects are freed at once), and its message index (channel → time and offset arrays).

    The buffer is allocated once at ``capacity`` bytes (a chunk's size, so records are copied in
    once, without the re-allocations of a growing ``bytearray``) and grows only past it.
    """

    def __init__(self, prefix: bytes = b"", capacity: int = 0) -> None:
        self.buffer = np.empty(max(capacity, len(prefix)), dtype=np.uint8)
        self.size = len(prefix)
        self.buffer[: self.size] = np.frombuffer(prefix, dtype=np.uint8)
        self.index: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.message_count = 0
        self.start_time = 2**64
        self.end_time = 0

    def records(self) -> memoryview:
        """The chunk's records (a view of the buffer)."""
        return self.buffer.data[: self.size]

    def add_block(self, records: _Bytes, channels: np.ndarray, times: np.ndarray, offsets: np.ndarray) -> None:
        """Append message records laid out by the caller (``offsets`` relative to ``records``)."""
        offsets = offsets + self.size
        records = np.frombuffer(records, dtype=np.uint8)
        end = self.size + len(records)
        if end > len(self.buffer):
            grown = np.empty(max(end, 2 * len(self.buffer)), dtype=np.uint8)
            grown[: self.size] = self.buffer[: self.size]
            self.buffer = grown
        self.buffer[self.size : end] = records
        self.size = end
        # message index order: channels in order of their first message, as mcap's Writer keeps them
        _, first = np.unique(channels, return_index=True)
        for channel_id in channels[np.sort(first)].tolist():
            mask = channels == channel_id
            self.index.setdefault(channel_id, []).append((times[mask], offsets[mask]))
        self.message_count += len(channels)
        self.start_time = min(self.start_time, int(times.min()))
        self.end_time = max(self.end_time, int(times.max()))

    def channel_index(self, channel_id: int) -> tuple[np.ndarray, np.ndarray]:
        parts = self.index[channel_id]
        return np.concatenate([t for t, _ in parts]), np.concatenate([o for _, o in parts])


_HEADER_DTYPE = np.dtype(
    [("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"), ("log", "<u8"), ("publish", "<u8")]
)  # packed: 31 bytes, the fixed part of a Message record


_HEADER_VOID = np.dtype((np.void, _HEADER_DTYPE.itemsize))  # a header as one bytes object

# zstd level 1, not the library's default 3: on run logs it is both smaller (3.27 vs 3.76 MB
# for a 10-s RAFNN run's chunks) and ~3x faster (measured with the disturbance case).
ZSTD_LEVEL = 1


_COMPRESSORS = threading.local()  # one zstd context per thread and level, reused (not one per chunk)


def zstd_compressor(level: int) -> zstandard.ZstdCompressor:
    """This thread's compressor at ``level`` (the same bytes as ``zstandard.compress(data, level)``)."""
    cache = _COMPRESSORS.__dict__.setdefault("by_level", {})
    if level not in cache:
        cache[level] = zstandard.ZstdCompressor(level=level)
    return cache[level]


def compress(data: bytes, compression: str, level: int = ZSTD_LEVEL) -> bytes:
    """A chunk's records compressed as MCAP names it (``zstd``, ``lz4`` or ``""`` for none)."""
    if compression == "zstd":
        return zstd_compressor(level).compress(data)
    if compression == "lz4":
        return lz4.frame.compress(data)
    return bytes(data)


class McapStream:
    """Writes one MCAP file record by record: chunked messages, attachments, metadata, summary.

    Call :meth:`add_message` in log-time order (any channel), :meth:`add_attachment` and
    :meth:`add_metadata` at any point (they go between chunks), then :meth:`finish` once.
    Channel ids are 1..n in the order given, each with its own schema (same id).
    """

    def __init__(
        self,
        stream: IO[bytes],
        channels: Sequence[ChannelDefinition],
        *,
        library: str,
        profile: str = "",
        compression: str = "zstd",
        compression_level: int = ZSTD_LEVEL,
        chunk_size: int = CHUNK_SIZE,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"unknown MCAP compression {compression!r}")
        self._stream = stream
        self._compression = compression
        self._level = compression_level
        self._chunk_size = chunk_size
        self._offset = 0
        self._data_crc = 0
        self.chunk_indexes: list[ChunkIndex] = []
        self.attachment_indexes: list[AttachmentIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self.schemas = [
            Schema(id=i, name=c.schema_name, encoding=c.schema_encoding, data=c.schema)
            for i, c in enumerate(channels, 1)
        ]
        self.channels = [
            Channel(id=i, topic=c.topic, message_encoding=c.message_encoding, schema_id=i, metadata={})
            for i, c in enumerate(channels, 1)
        ]
        self._message_counts = dict.fromkeys(range(1, len(self.channels) + 1), 0)
        self._start_time = 2**64
        self._end_time = 0
        self._workers: ThreadPoolExecutor | None = None
        self._queue: deque[tuple[Future, Callable[[Any], None]]] = deque()
        # the last chunk once end_messages() started its compression (False: it had no messages)
        self._last_chunk: tuple[Future, Callable[[Any], None]] | Literal[False] | None = None
        self._emit(MAGIC)
        self._emit_record(Header(profile=profile, library=library))
        # schemas and channels open the first chunk (as mcap.writer.Writer places them)
        self._chunk_capacity = chunk_size + _CHUNK_SLACK  # a chunk closes after the message that passes chunk_size
        self._chunk = _OpenChunk(
            b"".join(record_bytes(r) for pair in zip(self.schemas, self.channels, strict=True) for r in pair),
            self._chunk_capacity,
        )

    def _emit(self, data: bytes) -> int:
        """Append ``data`` to the data section; returns its offset."""
        start = self._offset
        self._stream.write(data)
        self._data_crc = crc32(data, self._data_crc)
        self._offset += len(data)
        return start

    def _emit_large_record(self, opcode: int, fields: bytes, data: bytes, *, with_crc: bool = False) -> tuple[int, int]:
        """A record of ``fields`` then ``data`` (u64-length-prefixed), and with ``with_crc`` the
        CRC of both (an attachment's), as ``mcap.records`` lays them out, without copying ``data``
        into it (a chunk's or an attachment's megabytes); returns its offset and length."""
        head = fields + struct.pack("<Q", len(data))
        length = len(head) + len(data) + 4 * with_crc
        offset = self._emit(struct.pack("<BQ", opcode, length) + head)
        self._emit(data)
        if with_crc:
            self._emit(struct.pack("<I", crc32(data, crc32(head))))
        return offset, 9 + length

    def _emit_record(self, record: McapRecord) -> tuple[int, int]:
        data = record_bytes(record)
        return self._emit(data), len(data)

    def add_message(self, channel_id: int, sequence: int, time: int, payload: bytes) -> None:
        """One message (``log_time`` = ``publish_time`` = ``time`` [ns])."""
        self.add_messages(np.array([channel_id]), np.array([sequence]), np.array([time]), [payload])

    def add_messages(
        self, channels: np.ndarray, sequences: np.ndarray, times: np.ndarray, payloads: Sequence[bytes]
    ) -> None:
        """Messages in file order: channel id, sequence, time [ns] (arrays) and payload of each.

        The records are laid out with numpy (one header array, one join); a chunk is closed after
        the message that takes it past ``chunk_size`` bytes, as ``mcap.writer.Writer`` does.
        """
        count = len(payloads)
        if count == 0:
            return
        lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=count)
        parts: list[bytes] = [b""] * (2 * count)
        parts[0::2] = message_headers(channels, sequences, times, lengths)
        parts[1::2] = payloads
        self.add_message_records(b"".join(parts), channels, times, MESSAGE_HEADER_SIZE + lengths)

    def add_message_records(
        self, records: _Bytes, channels: np.ndarray, times: np.ndarray, record_sizes: np.ndarray
    ) -> None:
        """Message records laid out by the caller (each :func:`message_headers`' header, then its
        payload), in file order, with each record's channel id, time [ns] and size [bytes]."""
        if self._last_chunk is not None:
            raise ValueError("no messages after end_messages()")
        count = len(record_sizes)
        if count == 0:
            return
        channels = np.asarray(channels, dtype=np.uint16)
        times = np.asarray(times, dtype=np.uint64)
        ends = np.cumsum(record_sizes)  # end of each record, relative to the first
        if int(ends[-1]) != len(records):
            raise ValueError(f"records of {len(records)} bytes, sizes sum to {int(ends[-1])}")
        for channel_id, n in zip(*np.unique(channels, return_counts=True), strict=True):
            self._message_counts[int(channel_id)] += int(n)
        view = np.frombuffer(records, dtype=np.uint8)
        start = 0
        while start < count:
            base = int(ends[start - 1]) if start else 0
            room = self._chunk_size - self._chunk.size  # the chunk closes once its size exceeds this
            # the first message after which the chunk is larger than chunk_size closes it
            stop = int(np.searchsorted(ends[start:] - base, room, side="right")) + start + 1
            stop = min(stop, count)
            offsets = np.concatenate(([0], ends[start : stop - 1] - base))
            self._chunk.add_block(view[base : int(ends[stop - 1])], channels[start:stop], times[start:stop], offsets)
            if self._chunk.size > self._chunk_size:
                self._close_chunk()
            start = stop

    def submit(self, function: Callable[..., object], *arguments: object) -> Future:
        """Run ``function(*arguments)`` on a compression thread (e.g. an attachment's encoding)."""
        if self._workers is None:
            self._workers = ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="mcap-compress")
        return self._workers.submit(function, *arguments)

    def _enqueue(self, future: Future, emit: Callable[[Any], None]) -> None:
        """``emit(result)`` once ``future`` is done and every record queued before it is out."""
        self._queue.append((future, emit))
        while self._queue and (self._queue[0][0].done() or len(self._queue) > PENDING):
            self._emit_next()

    def _emit_next(self) -> None:
        future, emit = self._queue.popleft()
        emit(future.result())

    def _drain(self) -> None:
        while self._queue:
            self._emit_next()

    def close(self) -> None:
        """Stop the compression threads (after :meth:`finish`, or when writing failed)."""
        if self._workers is not None:
            self._workers.shutdown(wait=True, cancel_futures=True)
            self._workers = None
        self._queue.clear()

    def _close_chunk(self) -> None:
        compressing = self._compress_chunk()
        if compressing is not None:
            self._enqueue(*compressing)

    def _compress_chunk(self) -> tuple[Future, Callable[[Any], None]] | None:
        """Start compressing the open chunk on the worker (a new chunk opens); its emission."""
        chunk = self._chunk
        if not chunk.message_count:
            return None
        self._chunk = _OpenChunk(capacity=self._chunk_capacity)
        self._start_time = min(self._start_time, chunk.start_time)
        self._end_time = max(self._end_time, chunk.end_time)
        data = chunk.records()  # no longer written to: compressed as it is, without a copy
        chunk.buffer = np.empty(0, dtype=np.uint8)
        size = len(data)
        compressed = self.submit(_compressed_with_crc, data, self._compression, self._level)
        del data  # the worker holds it until it is compressed
        return compressed, lambda done: self._emit_chunk(chunk, size, *done)

    def end_messages(self) -> None:
        """No more messages: the open (last) chunk is compressed from now on, on the worker.

        It is still written where :meth:`finish` writes it (after the attachments and metadata
        added until then), so the bytes are the same; only its compression starts earlier, beside
        what the caller does meanwhile (e.g. the last attachment's encoding).
        """
        if self._last_chunk is None:
            self._last_chunk = self._compress_chunk() or False

    def _emit_chunk(self, chunk: _OpenChunk, size: int, compressed: bytes, crc: int) -> None:
        start_time, end_time = chunk.start_time, chunk.end_time
        chunk_offset, chunk_length = self._emit_large_record(
            Opcode.CHUNK,
            struct.pack("<QQQI", start_time, end_time, size, crc) + _prefixed(self._compression),
            compressed,
        )
        index_offsets: dict[int, int] = {}
        index_parts: list[bytes] = []
        index_length = 0
        for channel_id in chunk.index:
            body = message_index_entries(*chunk.channel_index(channel_id))
            index_record = (
                _MESSAGE_INDEX_HEADER.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(body), channel_id, len(body)) + body
            )
            index_offsets[channel_id] = self._offset + index_length
            index_parts.append(index_record)
            index_length += len(index_record)
        self._emit(b"".join(index_parts))
        self.chunk_indexes.append(
            ChunkIndex(
                chunk_length=chunk_length,
                chunk_start_offset=chunk_offset,
                compression=self._compression,
                compressed_size=len(compressed),
                message_end_time=end_time,
                message_index_length=index_length,
                message_index_offsets=index_offsets,
                message_start_time=start_time,
                uncompressed_size=size,
            )
        )

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        self._drain()  # records leave in the order they were added
        offset, length = self._emit_record(Metadata(name=name, metadata=values))
        self.metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def add_attachment(self, name: str, media_type: str, data: bytes | Future, *, log_time: int = 0) -> None:
        """An attachment; ``data`` may be a :meth:`submit` future (written once it is done, in order)."""
        if isinstance(data, Future):
            self._enqueue(data, lambda done: self._emit_attachment(name, media_type, done, log_time))
            return
        self._drain()
        self._emit_attachment(name, media_type, data, log_time)

    def _emit_attachment(self, name: str, media_type: str, data: bytes, log_time: int) -> None:
        fields = struct.pack("<QQ", log_time, 0) + _prefixed(name) + _prefixed(media_type)  # 0: create time
        offset, length = self._emit_large_record(Opcode.ATTACHMENT, fields, data, with_crc=True)
        self.attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=length,
                create_time=0,
                log_time=log_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )

    def finish(self) -> None:
        """Last chunk, data end, the summary (schemas, channels, statistics, indexes), footer."""
        if self._last_chunk is None:
            self._close_chunk()
        elif self._last_chunk:
            self._enqueue(*self._last_chunk)
        self._drain()
        self.close()
        self._emit_record(DataEnd(self._data_crc))
        summary_start = self._offset
        groups: list[tuple[int, Sequence[McapRecord]]] = [
            (Opcode.SCHEMA, self.schemas),
            (Opcode.CHANNEL, self.channels),
            (Opcode.STATISTICS, [self._statistics()]),
            (Opcode.CHUNK_INDEX, self.chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self.attachment_indexes),
            (Opcode.METADATA_INDEX, self.metadata_indexes),
        ]
        summary = bytearray()
        offsets: list[SummaryOffset] = []
        for opcode, records in groups:  # every group, even empty, as mcap.writer.Writer does
            group = b"".join(record_bytes(record) for record in records)
            offsets.append(
                SummaryOffset(group_opcode=opcode, group_start=summary_start + len(summary), group_length=len(group))
            )
            summary += group
        summary_offset_start = summary_start + len(summary)
        summary += b"".join(record_bytes(offset) for offset in offsets)
        footer_fields = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        summary_crc = crc32(footer_fields, crc32(summary))
        self._stream.write(bytes(summary))
        self._stream.write(record_bytes(Footer(summary_start, summary_offset_start, summary_crc)))
        self._stream.write(MAGIC)

    def _statistics(self) -> Statistics:
        counts = {cid: n for cid, n in self._message_counts.items() if n}
        total = sum(counts.values())
        return Statistics(
            attachment_count=len(self.attachment_indexes),
            channel_count=len(self.channels),
            channel_message_counts=counts,
            chunk_count=len(self.chunk_indexes),
            message_count=total,
            message_end_time=self._end_time if total else 0,
            message_start_time=self._start_time if total else 0,
            metadata_count=len(self.metadata_indexes),
            schema_count=len(self.schemas),
        )


MESSAGE_HEADER_SIZE = _HEADER_DTYPE.itemsize


def message_headers(
    channels: np.ndarray, sequences: np.ndarray, times: np.ndarray, payload_sizes: np.ndarray
) -> list[bytes]:
    """The fixed part of each Message record (opcode, length, channel, sequence, log and publish
    time = ``times`` [ns]) for payloads of ``payload_sizes`` bytes, one bytes object each."""
    headers = np.empty(len(payload_sizes), dtype=_HEADER_DTYPE)
    headers["opcode"] = Opcode.MESSAGE
    headers["length"] = _MESSAGE_FIELDS_SIZE + np.asarray(payload_sizes, dtype=np.int64)
    headers["channel"] = channels
    headers["sequence"] = sequences
    headers["log"] = times
    headers["publish"] = times
    return cast(list[bytes], headers.view(_HEADER_VOID).tolist())


def message_index_entries(times: np.ndarray, offsets: np.ndarray) -> bytes:
    """A Message Index record's entries: (log time [ns], offset) pairs as little-endian u64.

    Filled column by column into a uint64 array: times past 2**53 ns (any epoch since 1970)
    stay exact, where stacking uint64 times with int64 offsets would promote both to float64.
    """
    entries = np.empty((len(times), 2), dtype="<u8")
    entries[:, 0] = times
    entries[:, 1] = offsets
    return entries.tobytes()


def _compressed_with_crc(data: bytes, compression: str, level: int) -> tuple[bytes, int]:
    """A chunk's records compressed, and their CRC (a worker's job: zstd releases the GIL)."""
    return compress(data, compression, level), crc32(data)


def _prefixed(text: str) -> bytes:
    """An MCAP string: u32 length, then UTF-8."""
    encoded = text.encode()
    return struct.pack("<I", len(encoded)) + encoded


def record_bytes(record: McapRecord) -> bytes:
    """The serialised form of one MCAP record."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()
