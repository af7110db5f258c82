"""Verify an MCAP file end to end before anything is read from it, in one streaming pass.

:func:`scan_log` walks the file record by record with bounded memory and checks everything the
format lets a reader check: the magic at both ends, every chunk's CRC (after decompressing it),
every attachment's CRC, the data section's CRC, the summary's CRC; and that the indexes say what
the messages are: every message index entry gives its message's offset, channel and exact log
time, and every message of an indexed chunk has one (:mod:`._chunk_messages`); every chunk's
message start and end time are its messages' first and last; the summary's chunk indexes point
at the chunks found, their message indexes and time ranges; the statistics count the messages
found, per channel, with their first and last log time. On the way it keeps the metadata
records, the attachments the caller asks for, and the summary's channels and statistics, so a
reader needs no second pass for them. Any damage is an :class:`InputError` naming the file and
what is damaged; a file cut off before its footer says that ``mcap recover`` can salvage its
intact chunks. A CRC field of 0 means "not computed" (the MCAP specification) and is not checked.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Schema, Statistics

from rafnn_cli.errors import InputError
from rafnn_cli.logs._chunk_messages import ChunkMessages, IndexDisagreement, MessageSpan, add_span, message_fields
from rafnn_cli.logs._mcap_bulk import MAGIC, crc32

_RECORD_HEADER = struct.Struct("<BQ")
_CHUNK_FIXED = struct.Struct("<QQQI")  # start time, end time, uncompressed size, uncompressed crc
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_FOOTER = struct.Struct("<QQI")


@dataclass(frozen=True)
class KeptAttachment:
    name: str
    media_type: str
    log_time: int
    data: bytes


@dataclass
class LogScan:
    """What one verified pass over a log found.

    ``metadata``: (name, map) of every metadata record in file order; ``attachments``: those the
    caller kept, in file order; ``channels``/``schemas``/``statistics`` from the summary (empty /
    None when the file has no summary section); ``channel_messages``: channel id → the count and
    first and last log time of its messages, as found in the data section.
    """

    size: int
    chunk_count: int = 0
    message_count_outside_chunks: int = 0
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    attachments: list[KeptAttachment] = field(default_factory=list)
    attachment_names: list[str] = field(default_factory=list)
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    statistics: Statistics | None = None
    channel_messages: dict[int, MessageSpan] = field(default_factory=dict)
    has_summary: bool = False
    cut_off: bool = False  # the file does not end with the MCAP magic


def _ends_with_magic(stream: IO[bytes], size: int) -> bool:
    stream.seek(size - len(MAGIC))
    ends = stream.read(len(MAGIC)) == MAGIC
    stream.seek(len(MAGIC))
    return ends


class _Damaged(Exception):
    """Internal: what is wrong (becomes the InputError's reason)."""


class _Truncated(Exception):
    """Internal: the file ends before its footer."""


def verify_log(path: Path) -> LogScan:
    """Check the log at ``path`` end to end (see the module docstring); returns what was found.

    Raises :class:`InputError` (exit 2, one line naming the file) when it is missing, not MCAP,
    truncated or damaged.
    """
    return scan_log(path)


def scan_log(path: Path, *, keep_attachment: Callable[[str], bool] = lambda _name: False) -> LogScan:
    """One verifying pass over ``path``; attachments whose name ``keep_attachment`` accepts are kept."""
    path = Path(path)
    try:
        stream = path.open("rb")
    except FileNotFoundError:
        raise InputError(str(path), "no such file") from None
    except IsADirectoryError:
        raise InputError(str(path), "is a directory, not an MCAP file") from None
    except OSError as error:
        raise InputError(str(path), f"cannot open: {error.strerror or error}") from None
    with stream:
        size = path.stat().st_size
        if stream.read(len(MAGIC)) != MAGIC:
            raise InputError(str(path), "not an MCAP file")
        scan = LogScan(size=size)
        try:
            if size < 2 * len(MAGIC) or not _ends_with_magic(stream, size):
                scan.cut_off = True
            _scan_records(stream, scan, keep_attachment)
        except _Truncated as error:
            raise InputError(
                str(path),
                f"truncated MCAP file ({error}); `mcap recover {path} -o recovered.mcap` can salvage its intact chunks",
            ) from None
        except _Damaged as error:
            raise InputError(str(path), f"damaged MCAP file: {error}") from None
        except (struct.error, ValueError, UnicodeDecodeError, EOFError) as error:
            raise InputError(str(path), f"damaged MCAP file: unreadable record ({error})") from None
    return scan


def _read_exactly(stream: IO[bytes], length: int, what: str) -> bytes:
    data = stream.read(length)
    if len(data) != length:
        raise _Truncated(f"cut off inside {what}")
    return data


def _scan_records(stream: IO[bytes], scan: LogScan, keep_attachment: Callable[[str], bool]) -> None:
    offset = len(MAGIC)
    data_crc = crc32(MAGIC)
    chunk_offsets: list[int] = []
    chunks: dict[int, ChunkMessages] = {}  # by offset: each chunk's time range and message indexes
    open_chunk: ChunkMessages | None = None  # the last chunk, while its message indexes follow it
    while True:
        header = stream.read(_RECORD_HEADER.size)
        if len(header) == 0:
            raise _Truncated(f"no footer; the file ends at byte {offset}, after {len(chunk_offsets)} chunks")
        if len(header) != _RECORD_HEADER.size:
            raise _Truncated(f"cut off at byte {offset}")
        opcode, length = _RECORD_HEADER.unpack(header)
        if length > scan.size - offset:
            if not scan.cut_off:
                raise _Damaged(f"the record at byte {offset} claims {length} bytes, past the end of the file")
            raise _Truncated(f"cut off inside a record at byte {offset}, after {len(chunk_offsets)} chunks")
        body = _read_exactly(stream, length, f"the record at byte {offset}")
        if opcode == Opcode.MESSAGE_INDEX:
            if open_chunk is None:
                raise _Damaged(f"the message index at byte {offset} follows no chunk")
            try:
                open_chunk.add_index(body, offset, _RECORD_HEADER.size + length)
            except IndexDisagreement as error:
                raise _Damaged(str(error)) from None
        elif open_chunk is not None:
            _close_chunk(open_chunk, scan)
            open_chunk = None
        if opcode == Opcode.DATA_END:
            (stored_crc,) = _U32.unpack_from(body)
            if stored_crc and stored_crc != data_crc:
                raise _Damaged("the data section fails its CRC check")
            offset += _RECORD_HEADER.size + length
            break
        if opcode == Opcode.FOOTER:  # a file without a data end record (allowed): no summary to check
            _check_footer(stream, body, offset, offset, crc32(header), scan)
            return
        data_crc = crc32(body, crc32(header, data_crc))
        if opcode == Opcode.CHUNK:
            open_chunk = chunks[offset] = _check_chunk(body, offset, len(chunk_offsets) + 1)
            chunk_offsets.append(offset)
        elif opcode == Opcode.ATTACHMENT:
            _check_attachment(body, offset, scan, keep_attachment)
        elif opcode == Opcode.METADATA:
            scan.metadata.append(_read_metadata(body))
        elif opcode == Opcode.MESSAGE:
            scan.message_count_outside_chunks += 1
            channel, log_time = message_fields(body)
            add_span(scan.channel_messages, channel, 1, log_time, log_time)
        # other opcodes (user-defined 0x80+, future ones) are skipped, as MCAP readers must;
        # their bytes are covered by the data section's CRC
        offset += _RECORD_HEADER.size + length
    scan.chunk_count = len(chunk_offsets)
    _scan_summary(stream, offset, scan, chunks)


def _close_chunk(chunk: ChunkMessages, scan: LogScan) -> None:
    """Check a chunk's messages against its indexes (all of them read) and count them in."""
    try:
        spans = chunk.check()
    except IndexDisagreement as error:
        raise _Damaged(str(error)) from None
    chunk.records = b""  # only its time range and index offsets are kept, for the summary's check
    for channel, span in spans.items():
        add_span(scan.channel_messages, channel, span.count, span.first_log_time, span.last_log_time)


def _string(body: bytes, at: int) -> tuple[str, int]:
    (length,) = _U32.unpack_from(body, at)
    end = at + 4 + length
    if end > len(body):
        raise _Damaged("a string runs past the end of its record")
    return body[at + 4 : end].decode("utf-8"), end


def _check_chunk(body: bytes, offset: int, number: int) -> ChunkMessages:
    """The chunk's records, decompressed and CRC-checked, to be checked against its indexes."""
    start_time, end_time, uncompressed_size, uncompressed_crc = _CHUNK_FIXED.unpack_from(body)
    compression, at = _string(body, _CHUNK_FIXED.size)
    (records_length,) = _U64.unpack_from(body, at)
    records = body[at + 8 : at + 8 + records_length]
    if len(records) != records_length:
        raise _Damaged(f"chunk {number} (byte {offset}) is shorter than its length field says")
    where = f"chunk {number} (byte {offset})"
    try:
        if compression == "zstd":
            data = zstandard.ZstdDecompressor().decompress(records, max_output_size=uncompressed_size)
        elif compression == "lz4":
            data = lz4.frame.decompress(records)
        elif compression == "":
            data = records
        else:
            raise _Damaged(f"{where} uses compression {compression!r}, which this reader does not know")
    except (zstandard.ZstdError, RuntimeError) as error:
        raise _Damaged(f"{where} does not decompress ({compression}: {error})") from None
    if len(data) != uncompressed_size:
        raise _Damaged(f"{where} decompresses to {len(data)} bytes, not the {uncompressed_size} it records")
    if uncompressed_crc and crc32(data) != uncompressed_crc:
        raise _Damaged(f"{where} fails its CRC check")
    return ChunkMessages(where, bytes(data), start_time, end_time)


def _check_attachment(body: bytes, offset: int, scan: LogScan, keep: Callable[[str], bool]) -> None:
    log_time, _create_time = struct.unpack_from("<QQ", body)
    name, at = _string(body, 16)
    media_type, at = _string(body, at)
    (data_length,) = _U64.unpack_from(body, at)
    end = at + 8 + data_length
    if end + 4 != len(body):
        raise _Damaged(f"attachment {name!r} (byte {offset}) has a wrong length")
    (stored_crc,) = _U32.unpack_from(body, end)
    if stored_crc and crc32(memoryview(body)[:end]) != stored_crc:
        raise _Damaged(f"attachment {name!r} (byte {offset}) fails its CRC check")
    scan.attachment_names.append(name)
    if keep(name):
        scan.attachments.append(KeptAttachment(name, media_type, log_time, body[at + 8 : end]))


def _read_metadata(body: bytes) -> tuple[str, dict[str, str]]:
    name, at = _string(body, 0)
    (map_length,) = _U32.unpack_from(body, at)
    at += 4
    end = at + map_length
    values: dict[str, str] = {}
    while at < end:
        key, at = _string(body, at)
        value, at = _string(body, at)
        values[key] = value
    return name, values


def _scan_summary(stream: IO[bytes], summary_start: int, scan: LogScan, chunks: dict[int, ChunkMessages]) -> None:
    summary_crc = 0
    offset = summary_start
    indexed_chunks: list[int] = []
    while True:
        header = stream.read(_RECORD_HEADER.size)
        if len(header) != _RECORD_HEADER.size:
            raise _Truncated(f"cut off inside the summary at byte {offset}; the data section is complete")
        opcode, length = _RECORD_HEADER.unpack(header)
        if length > scan.size - offset:
            if not scan.cut_off:
                raise _Damaged(f"the summary record at byte {offset} claims {length} bytes, past the end of the file")
            raise _Truncated(f"cut off inside the summary at byte {offset}; the data section is complete")
        body = _read_exactly(stream, length, "the summary")
        if opcode == Opcode.FOOTER:
            _check_footer(stream, body, offset, summary_start, crc32(header, summary_crc), scan)
            break
        summary_crc = crc32(body, crc32(header, summary_crc))
        record_stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.CHANNEL:
            channel = Channel.read(record_stream)
            scan.channels[channel.id] = channel
        elif opcode == Opcode.SCHEMA:
            schema = Schema.read(record_stream)
            scan.schemas[schema.id] = schema
        elif opcode == Opcode.STATISTICS:
            scan.statistics = Statistics.read(record_stream)
        elif opcode == Opcode.CHUNK_INDEX:
            index = ChunkIndex.read(record_stream)
            _check_chunk_index(index, chunks)
            indexed_chunks.append(index.chunk_start_offset)
        offset += _RECORD_HEADER.size + length
    scan.has_summary = offset > summary_start
    if indexed_chunks and sorted(indexed_chunks) != sorted(chunks):
        raise _Damaged("the summary's chunk index does not match the chunks in the file")
    if scan.statistics is not None:
        _check_statistics(scan.statistics, scan)


def _check_chunk_index(index: ChunkIndex, chunks: dict[int, ChunkMessages]) -> None:
    """A summary's chunk index against the chunk it points at (what an indexed reader trusts)."""
    chunk = chunks.get(index.chunk_start_offset)
    if chunk is None:
        raise _Damaged("the summary's chunk index does not match the chunks in the file")
    if (index.message_start_time, index.message_end_time) != (chunk.start_time, chunk.end_time):
        raise _Damaged(
            f"the summary's index of {chunk.where} gives message times {index.message_start_time}.."
            f"{index.message_end_time}, the chunk's messages are logged at {chunk.start_time}..{chunk.end_time}"
        )
    if index.message_index_offsets != chunk.index_offsets or index.message_index_length != chunk.index_length:
        raise _Damaged(f"the summary's index of {chunk.where} does not point at the chunk's message indexes")


def _check_statistics(statistics: Statistics, scan: LogScan) -> None:
    """The summary's statistics against the messages, chunks, attachments and metadata found."""
    spans = scan.channel_messages
    total = sum(span.count for span in spans.values())
    counted = {channel: span.count for channel, span in sorted(spans.items())}
    recorded = {channel: count for channel, count in sorted(statistics.channel_message_counts.items()) if count}
    if statistics.message_count != total or recorded != counted:
        raise _Damaged(
            f"the statistics count {statistics.message_count} messages (per channel {recorded}), "
            f"the file holds {total} ({counted})"
        )
    if total:
        first = min(span.first_log_time for span in spans.values())
        last = max(span.last_log_time for span in spans.values())
        if (statistics.message_start_time, statistics.message_end_time) != (first, last):
            raise _Damaged(
                f"the statistics give message times {statistics.message_start_time}..{statistics.message_end_time}, "
                f"the messages are logged at {first}..{last}"
            )
    found = {
        "chunk": (statistics.chunk_count, scan.chunk_count),
        "attachment": (statistics.attachment_count, len(scan.attachment_names)),
        "metadata": (statistics.metadata_count, len(scan.metadata)),
    }
    for what, (stated, counted_records) in found.items():
        if stated != counted_records:
            raise _Damaged(f"the statistics count {stated} {what} records, the file holds {counted_records}")


def _check_footer(
    stream: IO[bytes], body: bytes, footer_offset: int, summary_start: int, crc_so_far: int, scan: LogScan
) -> None:
    stored_start, _offset_start, stored_crc = _FOOTER.unpack(body)
    if stored_start not in (0, summary_start) or (stored_start == 0 and footer_offset != summary_start):
        raise _Damaged("the footer does not point at the summary")
    if stored_crc and crc32(body[:16], crc_so_far) != stored_crc:
        raise _Damaged("the summary fails its CRC check")
    tail = stream.read(len(MAGIC) + 1)
    if len(tail) < len(MAGIC):
        raise _Truncated("cut off in the closing magic, after the footer")
    if tail != MAGIC:
        raise _Damaged("the file does not end with the MCAP magic")
