"""A log's indexes say exactly what its messages are, and the verifying reader holds them to it.

Times are nanoseconds since 1970 (~1.7e18, past 2**53): the message index entries, the chunks'
and the chunk indexes' time ranges and the statistics are exact integers. Each defect an indexed
reader (Foxglove's) trips over is written on purpose, through the writer, and must be refused
by ``verify_log`` with one line naming the log; in the run store such a log is damaged: kept as it
is, and the run made again beside it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.records import Message, MessageIndex
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer

from rafnn_cli import runner
from rafnn_cli.config import load_case
from rafnn_cli.errors import InputError
from rafnn_cli.logs import _mcap_bulk
from rafnn_cli.logs.integrity import verify_log
from rafnn_cli.logs.runlog import DEFAULT_START_EPOCH_NS, write_run_log
from rafnn_cli.sim.specs import Run


def request(duration: float = 0.3) -> runner.RunRequest:
    case = load_case("simulation", duration=duration)
    (gain_set,) = runner.resolve_gain_sets(["pid"], ()).values()
    return runner.RunRequest(case, gain_set, 0)


@pytest.fixture(scope="module")
def run() -> Run:
    return runner.execute(request(1.5))


EXACT_ENTRIES = _mcap_bulk.message_index_entries  # the writer's, for the replacements that change its input


def float_rounded_entries(times: np.ndarray, offsets: np.ndarray) -> bytes:
    """The message index entries as the writer made them before: uint64 times stacked with int64
    offsets (numpy promotes both to float64, so times past 2**53 ns are rounded)."""
    return np.column_stack((times, offsets)).astype("<u8").tobytes()


def _write(path: Path, run: Run) -> Path:
    return write_run_log(path, run, {"case": "unit"})


def test_every_index_entry_is_its_message_log_time_exactly(tmp_path: Path, run: Run) -> None:
    """Read with mcap's own stream reader, not the project's: per channel, the index entries'
    times are the messages' log times, and those are the epoch plus whole milliseconds."""
    path = _write(tmp_path / "run.mcap", run)
    logged: dict[int, list[int]] = {}
    indexed: dict[int, list[int]] = {}
    with path.open("rb") as stream:
        for record in StreamReader(stream).records:
            if isinstance(record, Message):
                logged.setdefault(record.channel_id, []).append(record.log_time)
            elif isinstance(record, MessageIndex):
                indexed.setdefault(record.channel_id, []).extend(time for time, _offset in record.records)
    assert logged and {c: sorted(t) for c, t in indexed.items()} == {c: sorted(t) for c, t in logged.items()}
    joint_states = np.array(logged[1], dtype=np.int64)
    assert joint_states[0] == DEFAULT_START_EPOCH_NS > 2**53
    assert np.array_equal(joint_states - DEFAULT_START_EPOCH_NS, np.arange(len(joint_states)) * 1_000_000)


def _one_line_refusal(path: Path, *fragments: str) -> None:
    with pytest.raises(InputError) as caught:
        verify_log(path)
    line = str(caught.value)
    assert "\n" not in line and line.startswith(f"{path}: damaged MCAP file: "), line
    for fragment in fragments:
        assert fragment in line, (fragment, line)


def _shifted_statistics(field: str, by: int) -> Callable[[Any], Any]:
    original = _mcap_bulk.McapStream._statistics

    def statistics(self: Any) -> Any:
        stated = original(self)
        if field == "channel_message_counts":
            counts = dict(stated.channel_message_counts)
            counts[1] += by
            return dataclasses.replace(stated, channel_message_counts=counts)
        return dataclasses.replace(stated, **{field: getattr(stated, field) + by})

    return statistics


def _chunk_end_earlier() -> Callable[..., None]:
    original = _mcap_bulk.McapStream._emit_chunk

    def emit(self: Any, chunk: Any, *arguments: Any) -> None:
        chunk.end_time -= 1  # the chunk record and its chunk index both say so
        original(self, chunk, *arguments)

    return emit


def _chunk_index_later_start() -> Callable[..., Any]:
    original = _mcap_bulk.ChunkIndex

    def chunk_index(**fields: Any) -> Any:
        return original(**{**fields, "message_start_time": fields["message_start_time"] + 1})

    return chunk_index


DEFECTS: dict[str, tuple[str, Callable[[], Any], tuple[str, ...]]] = {
    # name: (what is replaced in _mcap_bulk, the replacement, what the refusal says)
    "index times through float64": (
        "message_index_entries",
        lambda: float_rounded_entries,
        ("chunk 1", "message index entries differ from their message's log time", "logged at 17356896000"),
    ),
    "an index entry left out": (
        "message_index_entries",
        lambda: lambda times, offsets: EXACT_ENTRIES(times[:-1], offsets[:-1]),
        ("chunk 1", "is in no message index"),
    ),
    "an index entry off its message": (
        "message_index_entries",
        lambda: lambda times, offsets: EXACT_ENTRIES(times, offsets + 1),
        ("chunk 1", "a message index entry points at offset", "not at a message"),
    ),
    "a chunk's end time": (
        "McapStream._emit_chunk",
        _chunk_end_earlier,
        ("chunk 1", "records message times", "its messages are logged at"),
    ),
    "a chunk index's start time": (
        "ChunkIndex",
        _chunk_index_later_start,
        ("the summary's index of chunk 1 (byte", "gives message times 1735689600000000001.."),
    ),
    "the statistics' end time": (
        "McapStream._statistics",
        lambda: _shifted_statistics("message_end_time", 1),
        ("the statistics give message times",),
    ),
    "the statistics' start time": (
        "McapStream._statistics",
        lambda: _shifted_statistics("message_start_time", -1),
        ("the statistics give message times",),
    ),
    "the statistics' count of a channel": (
        "McapStream._statistics",
        lambda: _shifted_statistics("channel_message_counts", 1),
        ("the statistics count", "the file holds"),
    ),
    "the statistics' chunk count": (
        "McapStream._statistics",
        lambda: _shifted_statistics("chunk_count", 1),
        ("the statistics count 2 chunk records, the file holds 1",),
    ),
}


@pytest.mark.parametrize("defect", list(DEFECTS))
def test_a_log_whose_indexes_disagree_with_its_messages_is_refused(
    tmp_path: Path, run: Run, monkeypatch: pytest.MonkeyPatch, defect: str
) -> None:
    good = _write(tmp_path / "good.mcap", run)
    verify_log(good)
    target, replacement, fragments = DEFECTS[defect]
    owner: Any = _mcap_bulk
    *parents, name = target.split(".")
    for parent in parents:
        owner = getattr(owner, parent)
    monkeypatch.setattr(owner, name, replacement())
    bad = _write(tmp_path / "bad.mcap", run)
    monkeypatch.undo()
    assert bad.read_bytes() != good.read_bytes()
    _one_line_refusal(bad, *fragments)


def test_an_old_log_with_a_float_rounded_index_is_damaged_kept_and_made_again_beside(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A store log the writer made before its index times were exact: Foxglove refuses it, so it
    is not reused; it is kept byte for byte and the run is made again under the next name, and
    that log (exact, byte-identical to one made afresh) is what later commands reuse."""
    monkeypatch.setattr(_mcap_bulk, "message_index_entries", float_rounded_entries)
    old = runner.run_to_log(request(), tmp_path)
    monkeypatch.undo()
    old_bytes = old.path.read_bytes()
    warnings: list[str] = []
    fresh = runner.run_to_log(request(), tmp_path, warn=warnings.append)
    assert not fresh.reused and fresh.path.name == f"{old.config_hash[:16]}-1.mcap"
    assert old.path.read_bytes() == old_bytes
    (warning,) = warnings
    assert str(old.path) in warning and "damaged" in warning and "differ from their message's log time" in warning
    verify_log(fresh.path)
    afresh = runner.run_to_log(request(), tmp_path / "afresh")
    assert fresh.path.read_bytes() == afresh.path.read_bytes()
    again = runner.run_to_log(request(), tmp_path, warn=warnings.append)
    assert again.reused and again.path == fresh.path


@pytest.mark.parametrize(
    "layout",
    [
        {},  # chunked, every index (mcap's defaults)
        {"index_types": IndexType.ALL & ~IndexType.MESSAGE},  # chunks without message indexes
        {"use_chunking": False, "index_types": IndexType.NONE},  # messages outside chunks
        {"chunk_size": 200},  # a chunk every few messages
    ],
    ids=["indexed", "no message index", "no chunks", "small chunks"],
)
def test_another_writers_log_verifies_and_its_messages_are_counted(tmp_path: Path, layout: dict[str, Any]) -> None:
    """mcap's own writer, channels interleaved out of log-time order: the verifying reader accepts
    each layout and counts every channel's messages, first and last log time, from the messages."""
    path = tmp_path / "other.mcap"
    times = {"/a": [DEFAULT_START_EPOCH_NS + 7, DEFAULT_START_EPOCH_NS + 1, 2**63 + 5], "/b": [3, 2**60 + 1]}
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD, **layout)
        writer.start()
        schema = writer.register_schema("s", "jsonschema", b"{}")
        ids = {topic: writer.register_channel(topic, "json", schema) for topic in times}
        for index in range(3):
            for topic, logged in times.items():
                if index < len(logged):
                    writer.add_message(ids[topic], logged[index], b"{}", logged[index], sequence=index)
        writer.finish()
    scan = verify_log(path)
    counted = {
        scan.channels[c].topic: (s.count, s.first_log_time, s.last_log_time) for c, s in scan.channel_messages.items()
    }
    assert counted == {topic: (len(logged), min(logged), max(logged)) for topic, logged in times.items()}
