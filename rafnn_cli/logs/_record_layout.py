"""MCAP message records of templated JSON messages, laid out by one compiled loop.

A run log's JSON message is constant text with a sample's numbers spliced in, e.g.
``{"position":[`` q1 ``,`` q2 ``,`` q3 ``],"velocity":[`` … Making each message (and each
number) a Python bytes object costs about a microsecond per message, ~50 000 of them in a 10-s
run. Here a channel's messages are a :class:`MessageTemplate` — constant text between slots —
and every slot takes the next number of a *stream*: the text of a whole array written by one
``orjson.dumps`` (the same shortest round-trip numbers, non-finite as ``null``, that it writes
for Python floats and ints). :func:`lay_out` then writes the records of every sample (each
channel's MCAP message header and payload, channel after channel, sample after sample) into one
buffer in a compiled loop that only copies bytes: the numbers' text is orjson's, byte for byte.

The stream text is read as tokens: a number is a maximal run of bytes other than ``[``, ``]``
and ``,`` (what orjson writes between the numbers of an array of arrays). It knows nothing of
runs; the MCAP message record's layout is :mod:`._mcap_bulk`'s (opcode, record length, channel,
sequence, log and publish time, then the payload).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import orjson
from mcap.opcode import Opcode
from numba import njit

from rafnn_cli.logs._mcap_bulk import MESSAGE_HEADER_SIZE

_NUMPY = orjson.OPT_SERIALIZE_NUMPY
_SEPARATOR = np.zeros(256, dtype=np.bool_)  # "[", "]" and "," separate the numbers of a stream
_SEPARATOR[list(b"[],")] = True
_FAILED = -1


class Streams:
    """The number streams of one piece: each the text of one array (``orjson.dumps``)."""

    def __init__(self) -> None:
        self.texts: list[bytes] = []

    def numbers(self, values: np.ndarray) -> int:
        """A stream of ``values``' numbers in row-major order (float64; non-finite: ``null``)."""
        return self._add(orjson.dumps(np.ascontiguousarray(values, dtype=np.float64), option=_NUMPY))

    def integers(self, values: np.ndarray) -> int:
        """A stream of ``values``' integers in row-major order (as ``b"%d"`` writes them)."""
        return self._add(orjson.dumps(np.ascontiguousarray(values, dtype=np.int64), option=_NUMPY))

    def _add(self, text: bytes) -> int:
        self.texts.append(text)
        return len(self.texts) - 1


@dataclass
class MessageTemplate:
    """One channel's messages: ``constants[0]``, a number of ``slots[0]``'s stream,
    ``constants[1]``, …, ``constants[-1]`` (one constant more than slots).

    A message is written for the samples ``first``, ``first + every``, … of a piece.
    """

    channel_id: int
    first: int = 0
    every: int = 1
    constants: list[bytes] = field(default_factory=lambda: [b""])
    slots: list[int] = field(default_factory=list)

    def text(self, constant: bytes) -> MessageTemplate:
        self.constants[-1] += constant
        return self

    def number(self, stream: int) -> MessageTemplate:
        """A slot: the next number of ``stream``."""
        self.slots.append(stream)
        self.constants.append(b"")
        return self

    def numbers(self, stream: int, count: int, separator: bytes = b",") -> MessageTemplate:
        """``count`` slots of ``stream``, ``separator`` between them (a JSON array's items)."""
        for index in range(count):
            if index:
                self.text(separator)
            self.number(stream)
        return self


@dataclass(frozen=True)
class Records:
    """Laid-out message records: ``data`` (headers and payloads, file order) and per record its
    ``template`` (index into the templates), ``sample`` (index in the piece) and ``size`` [bytes]."""

    data: np.ndarray
    template: np.ndarray
    sample: np.ndarray
    size: np.ndarray

    def payloads(self) -> list[bytes]:
        """Each record's payload (its bytes after the header), for tests and small writers."""
        ends = np.cumsum(self.size)
        data = self.data.tobytes()
        return [data[end - size + MESSAGE_HEADER_SIZE : end] for end, size in zip(ends, self.size, strict=True)]


def lay_out(templates: Sequence[MessageTemplate], streams: Streams, times: np.ndarray, first_sequence: int) -> Records:
    """The message records of ``len(times)`` samples: for each sample k, every template that has a
    message at k, in order, with sequence ``first_sequence + k`` and log = publish time ``times[k]``.

    Raises ``ValueError`` if a stream has fewer numbers than the templates take.
    """
    samples = len(times)
    texts = streams.texts
    blob = np.frombuffer(b"".join(texts), dtype=np.uint8) if texts else np.zeros(0, dtype=np.uint8)
    bounds = np.cumsum([0, *(len(t) for t in texts)]).astype(np.int64)
    pool = b"".join(c for t in templates for c in t.constants)
    constant_sizes = np.array([len(c) for t in templates for c in t.constants], dtype=np.int64)
    slot_start = np.cumsum([0, *(len(t.slots) for t in templates)]).astype(np.int64)
    slot_stream = np.array([s for t in templates for s in t.slots], dtype=np.int64)
    firsts = np.array([t.first for t in templates], dtype=np.int64)
    every = np.array([max(1, t.every) for t in templates], dtype=np.int64)
    counts = np.maximum(0, (samples - firsts + every - 1) // every)  # messages per template
    fixed = sum(
        int(n) * (MESSAGE_HEADER_SIZE + sum(map(len, t.constants))) for n, t in zip(counts, templates, strict=True)
    )
    total = int(counts.sum())
    out = np.empty(fixed + len(blob), dtype=np.uint8)  # the numbers' text is at most the streams'
    template = np.empty(total, dtype=np.int64)
    sample = np.empty(total, dtype=np.int64)
    size = np.empty(total, dtype=np.int64)
    written, records = _lay_out_records(
        out,
        blob,
        _SEPARATOR,
        bounds[:-1].copy(),
        bounds[1:].copy(),
        np.frombuffer(pool, dtype=np.uint8) if pool else np.zeros(0, dtype=np.uint8),
        np.concatenate(([0], np.cumsum(constant_sizes))).astype(np.int64),
        slot_start,
        slot_stream,
        np.array([t.channel_id for t in templates], dtype=np.int64),
        firsts,
        every,
        np.ascontiguousarray(times, dtype=np.int64),
        int(first_sequence),
        int(Opcode.MESSAGE),
        template,
        sample,
        size,
    )
    if written == _FAILED or records != total:
        raise ValueError("a message template takes more numbers than its stream holds")
    return Records(out[:written], template, sample, size)


@njit(cache=True, nogil=True)
def _put(out, position, value, width):  # pragma: no cover - compiled
    """``value`` as a little-endian unsigned integer of ``width`` bytes at ``position``."""
    for byte in range(width):
        out[position + byte] = (value >> (8 * byte)) & 0xFF


@njit(cache=True, nogil=True)
def _lay_out_records(
    out,
    blob,
    separator,
    cursors,
    stream_ends,
    pool,
    constant_offsets,
    slot_start,
    slot_stream,
    channel_ids,
    firsts,
    every,
    times,
    first_sequence,
    opcode,
    record_template,
    record_sample,
    record_size,
):  # pragma: no cover - compiled
    position = 0
    records = 0
    for k in range(len(times)):
        for t in range(len(channel_ids)):
            if k < firsts[t] or (k - firsts[t]) % every[t] != 0:
                continue
            start = position
            position += MESSAGE_HEADER_SIZE  # the header, written once the payload's size is known
            slots = slot_start[t + 1] - slot_start[t]
            constant = slot_start[t] + t  # this template's first constant
            for slot in range(slots + 1):
                for i in range(constant_offsets[constant + slot], constant_offsets[constant + slot + 1]):
                    out[position] = pool[i]
                    position += 1
                if slot == slots:
                    break
                stream = slot_stream[slot_start[t] + slot]
                cursor = cursors[stream]
                end = stream_ends[stream]
                while cursor < end and separator[blob[cursor]]:
                    cursor += 1
                if cursor == end:
                    return -1, records
                while not separator[blob[cursor]]:  # a stream's text ends with "]"
                    out[position] = blob[cursor]
                    position += 1
                    cursor += 1
                cursors[stream] = cursor
            out[start] = opcode
            _put(out, start + 1, position - start - 9, 8)  # the record's length: after opcode (1) and length (8)
            _put(out, start + 9, channel_ids[t], 2)
            _put(out, start + 11, first_sequence + k, 4)
            _put(out, start + 15, times[k], 8)  # log time
            _put(out, start + 23, times[k], 8)  # publish time
            record_template[records] = t
            record_sample[records] = k
            record_size[records] = position - start
            records += 1
    return position, records
