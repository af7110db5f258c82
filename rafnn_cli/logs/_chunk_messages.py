"""The messages of one MCAP chunk checked against the chunk's own fields and its message indexes.

A chunk records the log-time range of its messages (``message_start_time``,
``message_end_time``), and the Message Index records after it give, per channel, each message's
log time and offset in the chunk's records. An indexed reader (Foxglove's ``McapIndexedReader``)
trusts both: it picks chunks by their time range, orders messages by the index's times, and
refuses a message whose log time differs from its index entry. :class:`ChunkMessages` takes a
decompressed chunk and the index records that follow it, and checks that every index entry
points at the start of a message record of its channel with its log time, that every message
of the chunk is indexed exactly once (when the chunk has any index), and that the chunk's time
range is its messages' first and last log time. The entries are checked with numpy (one gather
per field), so a chunk of ~10^4 messages costs a few hundred microseconds; only the records no
index points at (the schema and channel records, or an unindexed chunk's messages) are walked
one by one. It knows nothing of runs.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np
from mcap.opcode import Opcode

_RECORD_HEADER = struct.Struct("<BQ")  # opcode, record length
_MESSAGE_FIELDS = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time
_INDEX_HEADER = struct.Struct("<HI")  # channel, entries length [bytes]
_ENTRY_SIZE = 16  # a message index entry: log time, offset (u64 each)
# the head of a Message record, packed (23 bytes): gathered at every index entry's offset at once
_MESSAGE_HEAD = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"), ("log", "<u8")])
_HEAD_BYTES = np.arange(_MESSAGE_HEAD.itemsize)


class IndexDisagreement(Exception):
    """A chunk's fields or message index disagree with its messages (the text says where)."""


@dataclass
class MessageSpan:
    """Messages of one channel: how many, the first and the last log time [ns] (exact integers)."""

    count: int
    first_log_time: int
    last_log_time: int

    def add(self, count: int, first: int, last: int) -> None:
        self.count += count
        self.first_log_time = min(self.first_log_time, first)
        self.last_log_time = max(self.last_log_time, last)


def add_span(spans: dict[int, MessageSpan], channel: int, count: int, first: int, last: int) -> None:
    """Count ``count`` messages of ``channel`` logged between ``first`` and ``last`` into ``spans``."""
    if channel in spans:
        spans[channel].add(count, first, last)
    else:
        spans[channel] = MessageSpan(count, first, last)


def message_fields(body: bytes) -> tuple[int, int]:
    """A Message record's channel id and log time, from its body (after opcode and length)."""
    channel, _sequence, log_time, _publish_time = _MESSAGE_FIELDS.unpack_from(body)
    return channel, log_time


@dataclass
class ChunkMessages:
    """One decompressed chunk (``records``), its recorded time range, and its message indexes.

    ``where`` names the chunk in error texts (``chunk 3 (byte 123456)``). :meth:`add_index`
    takes each Message Index record that follows it (with its offset in the file and its length
    [bytes]); :meth:`check` then compares, and returns the messages per channel.
    """

    where: str
    records: bytes
    start_time: int
    end_time: int
    index_offsets: dict[int, int] = field(default_factory=dict)  # channel → its index record's offset
    index_length: int = 0  # [bytes] the chunk's message index records, headers included
    _entries: list[tuple[int, np.ndarray]] = field(default_factory=list)

    def add_index(self, body: bytes, offset: int, length: int) -> None:
        """One Message Index record's ``body`` (after opcode and length), at ``offset`` in the file."""
        channel, entries_length = _INDEX_HEADER.unpack_from(body)
        entries = body[_INDEX_HEADER.size : _INDEX_HEADER.size + entries_length]
        if len(entries) != entries_length or entries_length % _ENTRY_SIZE:
            raise IndexDisagreement(f"the message index of channel {channel} after {self.where} has a wrong length")
        if channel in self.index_offsets:
            raise IndexDisagreement(f"{self.where} has two message indexes of channel {channel}")
        self.index_offsets[channel] = offset
        self.index_length += length
        self._entries.append((channel, np.frombuffer(entries, dtype="<u8").reshape(-1, 2)))

    def check(self) -> dict[int, MessageSpan]:
        """Check the indexes and time range against the messages; returns channel → their span."""
        data = np.frombuffer(self.records, dtype=np.uint8)
        spans: dict[int, MessageSpan] = {}
        times: list[np.ndarray] = []
        if self._entries:
            indexed_ends = self._check_entries(data, spans, times)
        else:
            indexed_ends = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        self._walk_unindexed(*indexed_ends, spans, times, indexed=bool(self._entries))
        if times:
            all_times = np.concatenate(times)
            first, last = int(all_times.min()), int(all_times.max())
            if (self.start_time, self.end_time) != (first, last):
                raise IndexDisagreement(
                    f"{self.where} records message times {self.start_time}..{self.end_time}, "
                    f"its messages are logged at {first}..{last}"
                )
        return spans

    def _check_entries(
        self, data: np.ndarray, spans: dict[int, MessageSpan], times: list[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every index entry against the message record at its offset; the records' (starts, ends)."""
        channels = np.concatenate([np.full(len(e), c, dtype=np.int64) for c, e in self._entries])
        entries = np.concatenate([e for _c, e in self._entries])
        index_times, offsets = entries[:, 0], entries[:, 1]
        size = len(data)
        if len(offsets) and int(offsets.max()) > size - _MESSAGE_HEAD.itemsize:
            bad = int(offsets.max())
            raise IndexDisagreement(f"{self.where}: a message index entry points at offset {bad}, past its records")
        starts = offsets.astype(np.int64)
        heads = np.take(data, starts[:, None] + _HEAD_BYTES).view(_MESSAGE_HEAD).ravel()
        opcodes = heads["opcode"]
        if not np.all(opcodes == Opcode.MESSAGE):
            bad = int(starts[np.argmax(opcodes != Opcode.MESSAGE)])
            raise IndexDisagreement(f"{self.where}: a message index entry points at offset {bad}, not at a message")
        lengths = heads["length"]
        if np.any(lengths > size):
            bad = int(starts[np.argmax(lengths > size)])
            raise IndexDisagreement(f"{self.where}: the message at offset {bad} claims more bytes than its chunk")
        message_channels = heads["channel"].astype(np.int64)
        log_times = heads["log"]
        wrong_channel = message_channels != channels
        if np.any(wrong_channel):
            i = int(np.argmax(wrong_channel))
            raise IndexDisagreement(
                f"{self.where}: the message index of channel {channels[i]} points at offset {starts[i]}, "
                f"a message of channel {message_channels[i]}"
            )
        wrong_time = log_times != index_times
        if np.any(wrong_time):
            i = int(np.argmax(wrong_time))
            raise IndexDisagreement(
                f"{self.where}: {int(wrong_time.sum())} of its {len(wrong_time)} message index entries differ from "
                f"their message's log time (channel {channels[i]}: entry {index_times[i]}, message at offset "
                f"{starts[i]} logged at {log_times[i]})"
            )
        order = np.argsort(starts, kind="stable")
        sorted_starts = starts[order]
        if np.any(sorted_starts[1:] == sorted_starts[:-1]):
            bad = int(sorted_starts[1:][np.argmax(sorted_starts[1:] == sorted_starts[:-1])])
            raise IndexDisagreement(f"{self.where}: the message at offset {bad} is indexed twice")
        ends = sorted_starts + _RECORD_HEADER.size + lengths[order].astype(np.int64)
        overlapping = ends[:-1] > sorted_starts[1:]
        if np.any(overlapping) or (len(ends) and int(ends[-1]) > size):
            raise IndexDisagreement(f"{self.where}: a message index entry points inside another record")
        for channel, channel_entries in self._entries:
            if len(channel_entries):
                channel_times = channel_entries[:, 0]
                add_span(spans, channel, len(channel_times), int(channel_times.min()), int(channel_times.max()))
        times.append(log_times)
        return sorted_starts, ends

    def _walk_unindexed(
        self,
        starts: np.ndarray,
        ends: np.ndarray,
        spans: dict[int, MessageSpan],
        times: list[np.ndarray],
        *,
        indexed: bool,
    ) -> None:
        """Walk the records between the indexed ones (all of them for an unindexed chunk): any
        message there is in no index (an error when the chunk has indexes), the rest must tile."""
        gap_starts = np.concatenate(([0], ends))
        gap_ends = np.concatenate((starts, [len(self.records)]))
        unindexed: list[int] = []
        for gap_start, gap_end in zip(
            gap_starts[gap_starts < gap_ends].tolist(), gap_ends[gap_starts < gap_ends].tolist(), strict=True
        ):
            at = gap_start
            while at < gap_end:
                if at + _RECORD_HEADER.size > gap_end:
                    raise IndexDisagreement(f"{self.where}: a record is cut off at offset {at} of its records")
                opcode, length = _RECORD_HEADER.unpack_from(self.records, at)
                end = at + _RECORD_HEADER.size + length
                if end > gap_end:
                    what = "its records" if gap_end == len(self.records) else "an indexed message"
                    raise IndexDisagreement(f"{self.where}: the record at offset {at} runs into {what}")
                if opcode == Opcode.MESSAGE:
                    if indexed:
                        raise IndexDisagreement(f"{self.where}: the message at offset {at} is in no message index")
                    channel, log_time = message_fields(self.records[at + _RECORD_HEADER.size : end])
                    add_span(spans, channel, 1, log_time, log_time)
                    unindexed.append(log_time)
                at = end
        if unindexed:
            times.append(np.array(unindexed, dtype=np.uint64))
