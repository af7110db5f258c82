"""Run ⇄ MCAP log, and log → polars frame.

A run log is an MCAP file of JSON messages with JSON-Schema schemas (Foxglove can plot
``/joint_states.position[0]``), one message per channel and control sample, ``log_time`` =
``publish_time`` = start epoch + simulated time [ns], zstd chunks. ``docs/log-schema.md``
describes every channel, field, unit, the metadata record ``rafnn.run`` and the frame's columns.

The messages are the record. Next to them the writer stores the frame they decode into as
byte-shuffled zstd column attachments (:data:`FRAME_PART_PREFIX`, one per 16 384 rows), so reading a log
of this tool back is a few milliseconds instead of decoding ~50 000 JSON messages; they are
built by the same code from the same values as the messages and used only when they agree with
the summary's message counts. Writing streams: a run given in pieces is written in bounded
memory (:func:`write_run_log_stream`). Every read verifies the whole file first
(:mod:`rafnn_cli.logs.integrity`: chunk, attachment, data and summary CRCs).

Any log with a ``/joint_states`` channel in the ROS ``sensor_msgs/JointState`` shape (JSON
encoded) reads into the same frame: the reference topic is configurable and aligned to the
joint states by time (the latest reference at or before each joint state).

Polars is imported only by the functions that build frames, so ``read_log_metadata`` stays cheap.
"""

from __future__ import annotations

import dataclasses
import gc
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
import orjson
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.records import Channel
from mcap.writer import LIBRARY_IDENTIFIER

from rafnn_cli import provenance
from rafnn_cli._atomic import write_atomically
from rafnn_cli.errors import InputError
from rafnn_cli.logs._mcap_bulk import (
    MESSAGE_ENCODING,
    ChannelDefinition,
    McapStream,
)
from rafnn_cli.logs.channels import (  # the channel model is the frame's: one definition of both
    ADAPTATION_PREFIX,
    ADAPTATION_TOPIC,
    ARRAY_CHANNELS,
    JOINT_STATES,
    JOINT_STATES_TOPIC,
    REFERENCE,
    REFERENCE_TOPIC,
    ROBOT_DESCRIPTION_TOPIC,
    TF_TOPIC,
    WRITTEN_CHANNELS,
    ChannelSpec,
    channel_arrays,
    joint_columns,
)
from rafnn_cli.logs.columns import MEDIA_TYPE as COLUMNS_MEDIA_TYPE
from rafnn_cli.logs.columns import ColumnsFormatError, decode_columns, encode_columns
from rafnn_cli.logs.integrity import LogScan, scan_log, verify_log
from rafnn_cli.logs.robot_model import (
    FRAME_TRANSFORMS_SCHEMA,
    STRING_SCHEMA,
    ArmModel,
    RobotModel,
    frame_transforms_template,
    urdf,
)
from rafnn_cli.sim.specs import RUN_SAMPLES

if TYPE_CHECKING:
    import polars as pl

    from rafnn_cli.logs._record_layout import MessageTemplate, Records, Streams
    from rafnn_cli.sim.specs import Run

__all__ = ["ArmModel", "verify_log"]

LOG_FORMAT = "rafnn.runlog/4"  # part of every configuration hash: a new format makes every run anew
METADATA_NAME = "rafnn.run"
JSON_KEYS = "json_keys"  # metadata key listing the keys whose values are JSON-encoded
FRAME_PART_PREFIX = "rafnn.frame/"  # + 00000.cols, 00001.cols, ... in row order (format: logs/columns.py)
FRAME_PART_ROWS = 16_384  # rows per columnar attachment (bounds the writer's memory: ~6 MB of values)
PIECE_SAMPLES = 2_048  # samples per piece when a whole run in memory is written
URDF_ATTACHMENT = "robot.urdf"
URDF_MEDIA_TYPE = "application/xml"
TF_RATE = 100.0  # [Hz] /tf is written at about this rate (Foxglove's 3D panel needs no more)
NANOSECONDS = 1_000_000_000
# 2025-01-01T00:00:00Z [ns]: a fixed default start epoch keeps the bytes deterministic, and
# Foxglove shows a real date instead of 1970-01-01
DEFAULT_START_EPOCH_NS = 1_735_689_600 * NANOSECONDS
_TIME_KEY = "_log_time"  # the frame's int64 join key before it becomes `time` [s]


ADAPTATION_SCHEMA_NAME = "rafnn/Adaptation"


@dataclass(frozen=True)
class RunLog:
    """A log read back: the frame (one row per ``/joint_states`` sample), metadata, names, topics.

    ``metadata`` is the decoded ``rafnn.run`` record (empty for a log another tool wrote);
    ``topics`` every topic in the log, sorted.
    """

    path: Path
    frame: pl.DataFrame
    metadata: dict[str, Any]
    joint_names: tuple[str, ...]
    topics: tuple[str, ...]


@dataclass(frozen=True)
class ChannelColumns:
    """One channel decoded: ``log_time`` [ns] (samples,) and frame columns name → (samples,)."""

    log_time: np.ndarray
    columns: dict[str, np.ndarray]


# ----------------------------------------------------------------------------------------------
# Writing


def write_run_log(
    path: Path,
    run: Run,
    metadata: Mapping[str, Any],
    *,
    arm: RobotModel | None = None,
    start_epoch_ns: int = DEFAULT_START_EPOCH_NS,
    compression: str = "zstd",
) -> Path:
    """Write ``run`` to the MCAP log ``path``, atomically; returns ``path``.

    The same as :func:`write_run_log_stream` over the run cut in pieces of
    :data:`PIECE_SAMPLES` samples (so the payloads of the whole run are never held at once).
    """
    return write_run_log_stream(
        path, run_pieces(run), metadata, arm=arm, start_epoch_ns=start_epoch_ns, compression=compression
    )


def write_run_log_stream(
    path: Path,
    pieces: Iterable[Run],
    metadata: Mapping[str, Any],
    *,
    arm: RobotModel | None = None,
    start_epoch_ns: int = DEFAULT_START_EPOCH_NS,
    compression: str = "zstd",
    tf_rate: float = TF_RATE,
) -> Path:
    """Write a run given as consecutive, non-overlapping pieces to the MCAP log ``path``.

    ``pieces`` are :class:`Run` objects holding samples k0..k1 of one run each (the loop's
    chunks, or slices of a whole run), in order; they are consumed one at a time and only the
    open MCAP chunk (~4 MiB) and the open columnar part (:data:`FRAME_PART_ROWS` rows) are held,
    so memory does not grow with the run. The last piece's status, failure and failure time are
    the run's. ``metadata`` (case, controller, gains, seed, config hash, ...) goes into the
    ``rafnn.run`` record together with package versions and git commit (unless given) and the
    run's status, joint and adaptation names and sample count; non-string values are stored
    JSON-encoded. ``arm`` adds ``/tf`` (at ~``tf_rate`` Hz), ``/robot_description`` and the URDF
    attachment. ``log_time`` = ``start_epoch_ns`` + simulated time [ns].

    Atomic (temporary file, fsync, rename); the same pieces and metadata give a byte-identical
    file. Parent directories are created; an unwritable location raises :class:`InputError`.
    Non-finite values are written as JSON ``null`` and read back as NaN.
    """
    if JSON_KEYS in metadata:
        raise ValueError(f"metadata key {JSON_KEYS!r} is reserved")
    path = Path(path)
    write_atomically(
        path,
        lambda stream: encode_run_log_stream(
            stream, pieces, metadata, arm=arm, start_epoch_ns=start_epoch_ns, compression=compression, tf_rate=tf_rate
        ),
        where=str(path),
    )
    return path


# The keywords of write_run_log_stream, which writes these bytes atomically: both are entry points
# (the run store publishes the bytes itself), so each states the options with their types and
# defaults where a caller reads them.
def encode_run_log_stream(
    stream: IO[bytes],
    pieces: Iterable[Run],
    metadata: Mapping[str, Any],
    *,
    arm: RobotModel | None = None,
    start_epoch_ns: int = DEFAULT_START_EPOCH_NS,
    compression: str = "zstd",
    tf_rate: float = TF_RATE,
) -> None:
    """The bytes of :func:`write_run_log_stream` written to ``stream`` (the run store publishes them)."""
    if JSON_KEYS in metadata:
        raise ValueError(f"metadata key {JSON_KEYS!r} is reserved")
    encoder = _RunLogEncoder(metadata, arm, int(start_epoch_ns), compression, tf_rate)
    with _garbage_collection_paused():
        encoder.write(stream, pieces)


def run_pieces(run: Run, samples: int = PIECE_SAMPLES) -> Iterator[Run]:
    """``run`` as consecutive pieces of at most ``samples`` samples (views, no copies)."""
    total = len(run.time)
    for start in range(0, max(total, 1), samples):
        yield _slice_run(run, slice(start, min(start + samples, total)))


def _slice_run(run: Run, window: slice) -> Run:
    arrays = {name: getattr(run, name)[window] for name in RUN_SAMPLES}
    return dataclasses.replace(run, **arrays)


class FrameTap:
    """Passes a run's pieces through to the writer and keeps some columns of the frame the log reads into.

    ``prefixes`` name frame columns (``error_position_``: every joint's); derived ones (the
    tracking error) are computed from the stored values as the reader computes them.
    :meth:`frame` is then ``time`` and those columns, the same values (bit for bit) as
    ``read_run_log`` gives for the written log, without reading it back or holding the whole
    run: only these columns, in arrays of ``rows`` rows (the run's sample count, if known; they
    grow when it is exceeded). :attr:`last` is the last piece (the run's status, failure,
    integration).
    """

    def __init__(self, prefixes: Sequence[str], rows: int = 0, start_epoch_ns: int = DEFAULT_START_EPOCH_NS) -> None:
        self.prefixes = tuple(prefixes)
        self.capacity = max(0, int(rows))
        self.start_epoch_ns = int(start_epoch_ns)
        self.columns: dict[str, np.ndarray] = {}
        self.filled = 0
        self.first_log_time: int | None = None
        self.last: Run | None = None

    def pieces(self, pieces: Iterable[Run]) -> Iterator[Run]:
        for piece in pieces:
            self.last = piece
            if self.prefixes and len(piece.time):
                self._keep(piece)
            yield piece

    def _keep(self, piece: Run) -> None:
        import polars as pl

        stored = pl.DataFrame(piece_frame_columns(piece, self.start_epoch_ns))
        derived = _with_applied_torque(_with_tracking_error(stored))
        log_time = stored.get_column(_TIME_KEY).to_numpy()
        if self.first_log_time is None:
            self.first_log_time = int(log_time[0])
        kept = {"time": (log_time - self.first_log_time) / NANOSECONDS}  # as the reader computes it
        kept.update({c: derived.get_column(c).to_numpy() for c in derived.columns if c.startswith(self.prefixes)})
        rows = len(log_time)
        if self.filled + rows > self.capacity or not self.columns:
            self.capacity = max(self.capacity, 2 * self.capacity if self.columns else 0, self.filled + rows)
            self.columns = {name: _grown(self.columns.get(name), self.filled, self.capacity) for name in kept}
        for name, values in kept.items():
            self.columns[name][self.filled : self.filled + rows] = values
        self.filled += rows

    def frame(self) -> pl.DataFrame:
        """``time`` [s] and the kept columns of every piece, in row order (contiguous)."""
        import polars as pl

        if not self.columns:
            return pl.DataFrame({"time": np.empty(0)})
        columns = {name: values[: self.filled] for name, values in self.columns.items()}
        self.columns = {}
        return pl.DataFrame(columns).select("time", *_ordered_columns(list(columns)))


def _grown(values: np.ndarray | None, filled: int, capacity: int) -> np.ndarray:
    grown = np.empty(capacity)
    if values is not None:
        grown[:filled] = values[:filled]
    return grown


@contextmanager
def _garbage_collection_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector while building ~10^5 acyclic objects (halves the time).

    The objects made here (floats, lists, bytes) hold no cycles; reference counting frees them.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


class _RunLogEncoder:
    """Lays out one run log from its pieces: messages, columnar parts, URDF, metadata, summary."""

    def __init__(
        self, metadata: Mapping[str, Any], arm: RobotModel | None, start_epoch_ns: int, compression: str, tf_rate: float
    ) -> None:
        self.metadata = metadata
        self.arm = arm
        self.start_epoch_ns = start_epoch_ns
        self.compression = compression
        self.tf_rate = tf_rate

    def write(self, stream: IO[bytes], pieces: Iterable[Run]) -> None:
        iterator = iter(pieces)
        first = next(iterator, None)
        if first is None:
            raise ValueError("a run log needs at least one piece of the run")
        channels = run_channels(tuple(first.adaptation_names), with_arm=self.arm is not None)
        library = f"rafnn {provenance.package_versions()['rafnn']}; {LIBRARY_IDENTIFIER}"
        mcap = McapStream(stream, channels, library=library, compression=self.compression)
        try:
            self._write(mcap, first, iterator)
        finally:
            mcap.close()

    def _write(self, mcap: McapStream, first: Run, iterator: Iterator[Run]) -> None:
        joint_names, adaptation_names = tuple(first.joint_names), tuple(first.adaptation_names)
        ids = {channel.topic: channel_id for channel_id, channel in enumerate(mcap.channels, 1)}
        tf_every = _tf_decimation(first.time, self.tf_rate)
        parts = _FramePartWriter(mcap)
        samples = 0
        last = first
        piece: Run | None = first
        add_previous: Callable[[], None] | None = None
        while piece is not None:
            if tuple(piece.joint_names) != joint_names or tuple(piece.adaptation_names) != adaptation_names:
                raise ValueError("the pieces of one run must have the same joint and adaptation names")
            if samples == 0 and self.arm is not None and len(piece.time):
                self._write_robot_description(mcap, ids, int(self.start_epoch_ns + nanoseconds(piece.time[:1])[0]))
            if samples < 2 <= samples + len(piece.time):  # the period from the run's first two samples
                tf_every = _tf_decimation(np.concatenate((last.time[:samples], piece.time))[:2], self.tf_rate)
            add_records = self._lay_out_piece(mcap, ids, piece, samples, tf_every)
            if add_previous is not None:
                add_previous()  # the previous piece's records, laid out meanwhile
            add_previous = add_records
            parts.add(piece_frame_columns(piece, self.start_epoch_ns))
            samples += len(piece.time)
            last = piece
            piece = next(iterator, None)
        if add_previous is not None:
            add_previous()
        mcap.end_messages()  # the last chunk compresses on the worker while the last part is encoded here
        parts.close()
        mcap.add_metadata(
            METADATA_NAME,
            _metadata_record(
                self.metadata,
                status=last.status,
                failure=last.failure,
                failure_time=last.failure_time,
                joint_names=joint_names,
                adaptation_names=adaptation_names,
                samples=samples,
                start_epoch_ns=self.start_epoch_ns,
                integration=getattr(last, "integration", None),
            ),
        )
        mcap.finish()

    def _write_robot_description(self, mcap: McapStream, ids: Mapping[str, int], time: int) -> None:
        assert self.arm is not None
        description = urdf(self.arm)
        mcap.add_message(ids[ROBOT_DESCRIPTION_TOPIC], 0, time, orjson.dumps({"data": description}))
        mcap.add_attachment(URDF_ATTACHMENT, URDF_MEDIA_TYPE, description.encode(), log_time=time)

    def _lay_out_piece(
        self, mcap: McapStream, ids: Mapping[str, int], piece: Run, first_sample: int, tf_every: int
    ) -> Callable[[], None]:
        """Start laying out the piece's messages, sample by sample (every channel of sample k, then
        its /tf message if it has one, then k + 1): its numbers' text here, the compiled loop
        (:mod:`._record_layout`, which releases the GIL) on the writer's worker thread while the
        caller goes on with the next piece. The function returned adds the records to the file
        (called in piece order, so the bytes are a serial writer's)."""
        if not len(piece.time):
            return lambda: None
        from rafnn_cli.logs._record_layout import lay_out

        log_time = self.start_epoch_ns + nanoseconds(piece.time)
        templates, streams = piece_templates(piece, log_time, ids, self.arm, first_sample, tf_every)
        laid_out = mcap.submit(lay_out, templates, streams, log_time, first_sample)
        channel_ids = np.array([ids[topic] for topic in _piece_topics(piece, self.arm)], dtype=np.uint16)

        def add() -> None:
            records = laid_out.result()
            mcap.add_message_records(
                records.data, channel_ids[records.template], log_time[records.sample], records.size
            )

        return add


class _FramePartWriter:
    """Collects the columnar copy's rows and writes an attachment per part (:mod:`.columns`)."""

    def __init__(self, mcap: McapStream) -> None:
        self.mcap = mcap
        self.pending: list[dict[str, np.ndarray]] = []
        self.rows = 0
        self.count = 0

    def add(self, columns: dict[str, np.ndarray]) -> None:
        """Queue a piece's rows; every full part of :data:`FRAME_PART_ROWS` rows is written now
        (so the parts do not depend on how the run was cut into pieces)."""
        rows = len(columns[_TIME_KEY])
        if not rows:
            return
        self.pending.append(columns)
        self.rows += rows
        while self.rows >= FRAME_PART_ROWS:
            self._flush(FRAME_PART_ROWS)

    def close(self) -> None:
        """The last part, encoded on the caller's thread (it has nothing else left to do, while
        the worker compresses the last chunks)."""
        if self.rows:
            self._flush(self.rows, here=True)

    def _flush(self, rows: int, here: bool = False) -> None:
        joined = {name: np.concatenate([part[name] for part in self.pending]) for name in self.pending[0]}
        columns = {name: values[:rows] for name, values in joined.items()}
        rest = {name: values[rows:] for name, values in joined.items()}
        self.rows -= rows
        self.pending = [rest] if self.rows else []
        name = f"{FRAME_PART_PREFIX}{self.count:05d}.cols"
        # compressed on a worker thread (or here), written in order
        data = encode_columns(columns) if here else self.mcap.submit(encode_columns, columns)
        self.mcap.add_attachment(name, COLUMNS_MEDIA_TYPE, data, log_time=int(columns[_TIME_KEY][0]))
        self.count += 1


def _tf_decimation(time: np.ndarray, tf_rate: float) -> int:
    """Every how many samples ``/tf`` is written (~``tf_rate`` Hz; every sample below that rate)."""
    if len(time) < 2 or tf_rate <= 0:
        return 1
    period = float(time[1] - time[0])
    return max(1, round(1.0 / (tf_rate * period))) if period > 0 else 1


def run_channels(adaptation_names: Sequence[str], *, with_arm: bool) -> list[ChannelDefinition]:
    """The channels of a run log, in channel-id order."""
    channels = [
        ChannelDefinition(spec.topic, spec.schema_name, orjson.dumps(channel_schema(spec))) for spec in WRITTEN_CHANNELS
    ]
    if adaptation_names:
        channels.append(
            ChannelDefinition(
                ADAPTATION_TOPIC, ADAPTATION_SCHEMA_NAME, orjson.dumps(adaptation_schema(adaptation_names))
            )
        )
    if with_arm:
        channels.append(ChannelDefinition(TF_TOPIC, "foxglove.FrameTransforms", orjson.dumps(FRAME_TRANSFORMS_SCHEMA)))
        channels.append(ChannelDefinition(ROBOT_DESCRIPTION_TOPIC, "std_msgs/msg/String", orjson.dumps(STRING_SCHEMA)))
    return channels


def _metadata_record(
    metadata: Mapping[str, Any],
    *,
    status: str,
    failure: str | None,
    failure_time: float | None,
    joint_names: Sequence[str],
    adaptation_names: Sequence[str],
    samples: int,
    start_epoch_ns: int,
    integration: Mapping[str, Any] | None = None,
) -> dict[str, str]:
    """The ``rafnn.run`` metadata record (map<string, string>) for the run and the caller's keys."""
    values: dict[str, Any] = dict(metadata)
    values.setdefault("versions", provenance.package_versions())
    values.setdefault("git_commit", provenance.git_commit())
    values.update(
        log_format=LOG_FORMAT,
        status=status,
        failure=failure,
        failure_time=failure_time,
        joint_names=list(joint_names),
        adaptation_names=list(adaptation_names),
        samples=samples,
        start_epoch_ns=start_epoch_ns,
    )
    if integration:  # how the loop integrated the run (time model, method, step counts)
        values["integration"] = dict(integration)
    return encode_metadata(values)


def encode_metadata(values: Mapping[str, Any]) -> dict[str, str]:
    """Strings as they are, everything else JSON; :data:`JSON_KEYS` lists the JSON keys."""
    record: dict[str, str] = {}
    json_keys: list[str] = []
    for key in sorted(values):
        value = values[key]
        if isinstance(value, str):
            record[key] = value
            continue
        try:
            record[key] = orjson.dumps(value, option=orjson.OPT_SORT_KEYS | orjson.OPT_SERIALIZE_NUMPY).decode()
        except TypeError as error:
            raise ValueError(f"metadata {key!r}: cannot encode as JSON: {error}") from error
        json_keys.append(key)
    record[JSON_KEYS] = orjson.dumps(json_keys).decode()
    return dict(sorted(record.items()))


def decode_metadata(record: Mapping[str, str]) -> dict[str, Any]:
    """Inverse of :func:`encode_metadata`."""
    json_keys = set(orjson.loads(record.get(JSON_KEYS, "[]")))
    return {
        key: orjson.loads(value) if key in json_keys else value for key, value in record.items() if key != JSON_KEYS
    }


def piece_frame_columns(piece: Run, start_epoch_ns: int) -> dict[str, np.ndarray]:
    """The columnar copy's columns for ``piece``: ``_log_time`` [ns] and the stored columns.

    The values the reader decodes from the messages (non-finite → NaN); derived columns (the
    tracking error) are left out, the reader computes them as it does for the messages.
    """
    columns: dict[str, np.ndarray] = {_TIME_KEY: start_epoch_ns + nanoseconds(piece.time)}
    arrays = channel_arrays(piece, written=True)
    for spec in WRITTEN_CHANNELS:
        for field, values in zip(spec.fields, arrays[spec.topic][: len(spec.fields)], strict=True):
            columns.update(joint_columns(field.column, _as_json_values(values)))
    if piece.adaptation_names:
        adaptation = _as_json_values(piece.adaptation)
        columns.update({ADAPTATION_PREFIX + name: adaptation[:, i] for i, name in enumerate(piece.adaptation_names)})
    return columns


def nanoseconds(time: np.ndarray) -> np.ndarray:
    """Times [s] → integer nanoseconds (rounded), int64."""
    return np.rint(np.asarray(time, dtype=np.float64) * NANOSECONDS).astype(np.int64)


def _as_json_values(values: np.ndarray) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    return np.where(np.isfinite(array), array, np.nan)


def _piece_topics(piece: Run, arm: RobotModel | None) -> list[str]:
    """The topics of a piece's messages, in the order of a sample's messages."""
    topics = [spec.topic for spec in WRITTEN_CHANNELS]
    if piece.adaptation_names:
        topics.append(ADAPTATION_TOPIC)
    if arm is not None:
        topics.append(TF_TOPIC)
    return topics


def piece_records(
    piece: Run,
    log_time: np.ndarray,
    first_sample: int,
    ids: Mapping[str, int],
    arm: RobotModel | None = None,
    tf_every: int = 1,
) -> Records:
    """The MCAP message records of ``piece`` (samples ``first_sample``… of the run), channel ids
    ``ids``, in the order of :func:`_piece_topics` (:func:`piece_templates` laid out)."""
    from rafnn_cli.logs._record_layout import lay_out

    return lay_out(*piece_templates(piece, log_time, ids, arm, first_sample, tf_every), log_time, first_sample)


def piece_templates(
    piece: Run,
    log_time: np.ndarray,
    ids: Mapping[str, int],
    arm: RobotModel | None = None,
    first_sample: int = 0,
    tf_every: int = 1,
) -> tuple[list[MessageTemplate], Streams]:
    """The message templates of ``piece``'s records and their number streams (channel ids ``ids``).

    Every (samples, joints) array's numbers are written by one orjson call (the same shortest
    round-trip numbers, non-finite as ``null``, as it writes Python floats) and spliced into one
    template per channel; ``/tf`` (with ``arm``) on the run's samples 0, ``tf_every``, ….
    """
    from rafnn_cli.logs import _record_layout as layout  # numba: not imported by the readers

    streams = layout.Streams()
    joints = len(piece.joint_names)
    stamp = streams.integers(np.stack(np.divmod(log_time, NANOSECONDS), axis=-1))
    joint_state = streams.numbers(np.hstack((piece.position, piece.velocity, piece.applied)))
    templates = [
        layout.MessageTemplate(ids[JOINT_STATES_TOPIC])
        .text(b'{"header":{"stamp":{"sec":')
        .number(stamp)
        .text(b',"nsec":')
        .number(stamp)
        .text(b'},"frame_id":""},"name":%b,"position":[' % orjson.dumps(list(piece.joint_names)))
        .numbers(joint_state, joints)
        .text(b'],"velocity":[')
        .numbers(joint_state, joints)
        .text(b'],"effort":[')
        .numbers(joint_state, joints)
        .text(b"]}")
    ]
    arrays = channel_arrays(piece, written=True)
    for spec in WRITTEN_CHANNELS[1:]:
        values = arrays[spec.topic][: len(spec.fields)]
        stream = streams.numbers(np.hstack(values))
        template = layout.MessageTemplate(ids[spec.topic])
        for index, field in enumerate(spec.fields):
            template.text((b'],"' if index else b'{"') + field.name.encode() + b'":[').numbers(stream, joints)
        templates.append(template.text(b"]}"))
    if piece.adaptation_names:
        stream = streams.numbers(piece.adaptation)
        template = layout.MessageTemplate(ids[ADAPTATION_TOPIC])
        for index, name in enumerate(piece.adaptation_names):
            template.text((b"," if index else b"{") + orjson.dumps(name) + b":").number(stream)
        templates.append(template.text(b"}"))
    if arm is not None:
        first_tf = (-first_sample) % tf_every
        positions = np.asarray(piece.position, dtype=np.float64)[first_tf::tf_every]
        stamps = np.divmod(log_time[first_tf::tf_every], NANOSECONDS)
        templates.append(frame_transforms_template(arm, ids[TF_TOPIC], streams, np.stack(stamps, axis=-1), positions))
        templates[-1].first, templates[-1].every = first_tf, tf_every
    return templates, streams


def piece_payloads(piece: Run, log_time: np.ndarray, arm: RobotModel | None = None) -> dict[str, list[bytes]]:
    """Topic → the JSON payload of each of ``piece``'s messages (the records' payloads)."""
    topics = _piece_topics(piece, arm)
    ids = {topic: index + 1 for index, topic in enumerate(topics)}
    records = piece_records(piece, log_time, 0, ids, arm, _tf_decimation(piece.time, TF_RATE))
    payloads: dict[str, list[bytes]] = {topic: [] for topic in topics}
    for index, payload in zip(records.template.tolist(), records.payloads(), strict=True):
        payloads[topics[index]].append(payload)
    return payloads


def channel_schema(spec: ChannelSpec) -> dict[str, Any]:
    """The JSON Schema of a per-joint-array channel (JointState adds ``header`` and ``name``)."""
    properties: dict[str, Any] = {}
    if spec.topic == JOINT_STATES_TOPIC:
        properties["header"] = _HEADER_SCHEMA
        properties["name"] = {"type": "array", "items": {"type": "string"}, "description": "joint names, joint order"}
    for field in spec.fields:
        properties[field.name] = {
            "type": "array",
            "items": {"type": ["number", "null"]},
            "description": f"{field.description} [{field.unit}], per joint (null: not finite)",
        }
    return {"title": spec.schema_name, "description": spec.description, "type": "object", "properties": properties}


def adaptation_schema(names: Sequence[str]) -> dict[str, Any]:
    """The JSON Schema of ``/adaptation``: one number per logged controller internal."""
    properties = {name: {"type": ["number", "null"]} for name in names}
    return {
        "title": ADAPTATION_SCHEMA_NAME,
        "description": "the controller's internal state worth watching",
        "type": "object",
        "properties": properties,
    }


_HEADER_SCHEMA = {
    "type": "object",
    "properties": {
        "stamp": {
            "type": "object",
            "title": "time",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
            "description": "log time (start epoch + simulated time), Foxglove's time shape",
        },
        "frame_id": {"type": "string"},
    },
}


# ----------------------------------------------------------------------------------------------
# Reading


def is_frame_part(name: str) -> bool:
    """Whether an attachment is one part of the columnar copy."""
    return name.startswith(FRAME_PART_PREFIX)


def read_log_metadata(path: Path) -> dict[str, Any]:
    """The decoded ``rafnn.run`` record of the log at ``path`` (empty if it has none).

    The file is verified end to end first (:func:`verify_log`); a damaged log raises
    :class:`InputError`. Messages are not decoded.
    """
    path = Path(path)
    return _metadata_of(path, scan_log(path))


def read_run_log(
    path: Path,
    *,
    joint_states_topic: str = JOINT_STATES_TOPIC,
    reference_topic: str = REFERENCE_TOPIC,
    use_columnar: bool = True,
    joints: Sequence[str] | None = None,
) -> RunLog:
    """Read the log at ``path`` into a :class:`RunLog` (one frame row per joint-state message).

    The file is verified first (every CRC, the summary; :func:`verify_log`). Columns (j =
    1..n): ``time`` [s] from the first joint state; ``position_j``, ``velocity_j``,
    ``effort_j``; ``ref_position_j``, ``ref_velocity_j``, ``ref_acceleration_j``;
    ``error_position_j``, ``error_velocity_j`` (from ``/tracking_error``, else computed from the
    reference); ``control_desired_j``, ``control_commanded_j``, ``control_applied_j``;
    ``disturbance_j``; ``adaptation.<name>``. Columns of absent channels or fields are absent.
    Other channels are aligned to the joint states by time (the latest at or before each row).
    ``use_columnar=False`` decodes the messages even when the log carries the columnar copy.
    Channels may be JSON or ROS 2 CDR (``sensor_msgs/msg/JointState``, and as the reference also
    ``control_msgs/msg/JointTrajectoryControllerState``); joints are matched by name between
    the channels that name them, and ``joints`` chooses and orders them (columns j = 1..n follow
    it). Problems raise :class:`InputError`.
    """
    path = Path(path)
    default_topics = (joint_states_topic, reference_topic) == (JOINT_STATES_TOPIC, REFERENCE_TOPIC)
    keep = is_frame_part if use_columnar and default_topics and not joints else (lambda _name: False)
    scan = scan_log(path, keep_attachment=keep)
    metadata = _metadata_of(path, scan)
    with _garbage_collection_paused():
        frame = _read_columnar_frame(scan) if scan.attachments else None
        if frame is not None:
            topics = tuple(sorted({channel.topic for channel in scan.channels.values()}))
            names = tuple(metadata.get("joint_names", ()))
        else:
            with _open_reader(path) as reader:
                channels = scan.channels if scan.has_summary else _scanned_channels(reader)
                topics = tuple(sorted({channel.topic for channel in channels.values()}))
                if joint_states_topic not in topics:
                    listed = ", ".join(topics) or "none"
                    raise InputError(str(path), f"no {joint_states_topic!r} channel (topics: {listed})")
                frame, names = _read_message_frame(path, reader, channels, joint_states_topic, reference_topic, joints)
    joint_names = names or _default_joint_names(frame)
    return RunLog(path=path, frame=frame, metadata=metadata, joint_names=joint_names, topics=topics)


@contextmanager
def _open_reader(path: Path) -> Iterator[McapReader]:
    """mcap's reader on a file :func:`scan_log` has verified."""
    try:
        stream = path.open("rb")
    except OSError as error:
        raise InputError(str(path), f"cannot open: {error.strerror or error}") from error
    with stream:
        try:
            yield make_reader(stream, validate_crcs=True)
        except (McapError, struct.error, EOFError, RuntimeError) as error:
            raise InputError(str(path), f"cannot read the MCAP data: {error}") from error


def _metadata_of(path: Path, scan: LogScan) -> dict[str, Any]:
    records = [values for name, values in scan.metadata if name == METADATA_NAME]
    if not records:
        return {}
    try:
        return decode_metadata(records[-1])
    except orjson.JSONDecodeError as error:
        raise InputError(str(path), f"metadata {METADATA_NAME!r} holds invalid JSON: {error}") from error


def _scanned_channels(reader: McapReader) -> dict[int, Channel]:
    # A log without a summary section (valid, e.g. written by a streaming recorder): scan it.
    return {channel.id: channel for _schema, channel, _message in reader.iter_messages(log_time_order=False)}


def _read_columnar_frame(scan: LogScan) -> pl.DataFrame | None:
    """The frame from the columnar parts, if they agree with the summary's joint-state count.

    Parts in a format this reader does not know (an older log's Arrow copy) are not used: the
    messages are read instead.
    """
    if scan.statistics is None:
        return None
    import polars as pl

    try:
        parts = [decode_columns(attachment.data) for attachment in scan.attachments]
    except ColumnsFormatError:
        return None
    columns = {name: np.concatenate([part[name] for part in parts]) for name in parts[0]}
    joint_state_ids = [cid for cid, channel in scan.channels.items() if channel.topic == JOINT_STATES_TOPIC]
    expected_rows = sum(scan.statistics.channel_message_counts.get(cid, 0) for cid in joint_state_ids)
    log_time = columns.get(_TIME_KEY)
    if expected_rows == 0 or log_time is None or len(log_time) != expected_rows:
        return None
    return _finish_frame(pl.DataFrame(columns), log_time)


def _read_message_frame(
    path: Path,
    reader: McapReader,
    channels: Mapping[int, Channel],
    joint_states_topic: str,
    reference_topic: str,
    joints: Sequence[str] | None = None,
) -> tuple[pl.DataFrame, tuple[str, ...]]:
    specs = {joint_states_topic: JOINT_STATES, reference_topic: REFERENCE}
    for spec in ARRAY_CHANNELS[2:]:
        specs.setdefault(spec.topic, spec)
    # the optional channels (/tracking_error, /control, /disturbance, /adaptation) are read when
    # JSON (rafnn's own); their CDR forms (`rafnn export --ros2`) are other types, listed only
    required = (joint_states_topic, reference_topic)
    wanted = [
        topic
        for topic in dict.fromkeys([*specs, ADAPTATION_TOPIC])  # a topic chosen as /adaptation: read as chosen
        if any(
            c.topic == topic and (topic in required or c.message_encoding == MESSAGE_ENCODING)
            for c in channels.values()
        )
    ]
    raw = _collect_messages(path, reader, channels, wanted)
    if not raw[joint_states_topic][0]:
        raise InputError(str(path), f"channel {joint_states_topic!r} has no messages")
    base_times, base_messages = raw[joint_states_topic]
    # the frame's joints: those asked for, else the first row's (the earliest message; file order among equal times)
    first_row = base_messages[int(np.argmin(base_times))]
    names_wanted = list(joints) if joints else list(first_row.get("name") or [])
    base, names = _decode_joint_states(
        path,
        joint_states_topic,
        (raw[joint_states_topic][0], _select_joints(path, joint_states_topic, base_messages, names_wanted)),
    )
    n_joints = sum(1 for column in base.columns if column.startswith("position_"))
    others: list[ChannelColumns] = []
    for topic in wanted:
        if topic == joint_states_topic or not raw[topic][0]:
            continue
        if topic in specs:
            times, messages = raw[topic]
            selected = _select_joints(path, topic, messages, names_wanted)
            others.append(_decode_array_channel(path, topic, specs[topic], (times, selected), n_joints))
        else:  # rafnn's /adaptation
            others.append(_decode_adaptation(path, topic, raw[topic]))
    return assemble_frame(base, others), names


_PER_JOINT_FIELDS = ("position", "velocity", "effort", "acceleration")


def _select_joints(
    path: Path, topic: str, messages: list[dict[str, Any]], wanted: Sequence[str]
) -> list[dict[str, Any]]:
    """Messages with their per-joint arrays in the order of ``wanted`` (matched by ``name``).

    A message without names is kept as it is (its arrays are in joint order, as rafnn's own
    channels are). A wanted joint a named message lacks is an :class:`InputError`.
    """
    if not wanted:
        return messages
    wanted = list(wanted)
    selected = []
    for message in messages:
        names = message.get("name") or []
        if not names or names == wanted:
            selected.append(message)
            continue
        index = {name: i for i, name in enumerate(names)}
        missing = [name for name in wanted if name not in index]
        if missing:
            raise InputError(
                str(path), f"channel {topic!r}: no joint {missing[0]!r} (its joints: {', '.join(map(str, names))})"
            )
        order = [index[name] for name in wanted]
        reordered = dict(message, name=wanted)
        for field in _PER_JOINT_FIELDS:
            values = message.get(field)
            if isinstance(values, list) and len(values) == len(names):
                reordered[field] = [values[i] for i in order]
        selected.append(reordered)
    return selected


def _collect_messages(
    path: Path, reader: McapReader, channels: Mapping[int, Channel], topics: Sequence[str]
) -> dict[str, tuple[list[int], list[dict[str, Any]]]]:
    """Topic → (log times, messages as dicts), in file order: JSON decoded as is, CDR (ROS 2)
    JointState and JointTrajectoryControllerState as JointState-shaped dicts."""
    encodings = {channel.topic: channel.message_encoding for channel in channels.values()}
    for topic in topics:
        if encodings[topic] not in (MESSAGE_ENCODING, "cdr"):
            raise InputError(
                str(path),
                f"channel {topic!r} has message encoding {encodings[topic]!r}; only JSON and ROS 2 CDR are read",
            )
    times: dict[str, list[int]] = {topic: [] for topic in topics}
    payloads: dict[str, list[Any]] = {topic: [] for topic in topics}
    cdr = _CdrDecoder(path)
    for schema, channel, message in reader.iter_messages(topics=list(topics), log_time_order=False):
        times[channel.topic].append(message.log_time)
        if channel.message_encoding == "cdr":
            payloads[channel.topic].append(cdr.decode(channel.topic, schema, message.data))
        else:
            payloads[channel.topic].append(message.data)
    collected = {}
    for topic in topics:
        messages = payloads[topic]
        if encodings[topic] == MESSAGE_ENCODING:
            messages = _decode_payloads(path, topic, messages)
        collected[topic] = (times[topic], messages)
    return collected


class _CdrDecoder:
    """ROS 2 CDR payloads → JointState-shaped dicts (see :mod:`rafnn_cli.logs.ros2`)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.decoders: dict[int, Any] = {}

    def decode(self, topic: str, schema: Any, data: bytes) -> dict[str, Any]:
        from rafnn_cli.logs import ros2

        name = schema.name if schema is not None else ""
        if schema is None or schema.encoding != "ros2msg" or name not in ros2.READ_TYPES:
            readable = " or ".join(ros2.READ_TYPES)
            raise InputError(
                str(self.path), f"channel {topic!r} is CDR of type {name or 'unknown'!r}; only {readable} is read"
            )
        decoder = self.decoders.get(schema.id)
        if decoder is None:
            from mcap_ros2.decoder import DecoderFactory

            decoder = DecoderFactory().decoder_for("cdr", schema)
            if decoder is None:  # pragma: no cover (the factory handles every ros2msg schema)
                raise InputError(str(self.path), f"channel {topic!r}: cannot decode its CDR schema {name!r}")
            self.decoders[schema.id] = decoder
        try:
            message = decoder(data)
        except Exception as error:  # a malformed payload: whatever the CDR library raises
            raise InputError(str(self.path), f"channel {topic!r}: a CDR message does not decode ({error})") from None
        converted = ros2.as_joint_state(name, message)
        assert converted is not None
        return converted


def _decode_payloads(path: Path, topic: str, payloads: list[bytes]) -> list[Any]:
    try:
        messages = orjson.loads(b"[" + b",".join(payloads) + b"]")
    except orjson.JSONDecodeError as error:
        raise InputError(str(path), f"channel {topic!r}: a message is not valid JSON ({error})") from error
    if not all(isinstance(message, dict) for message in messages):
        raise InputError(str(path), f"channel {topic!r}: a message is not a JSON object")
    return messages


def _decode_joint_states(
    path: Path, topic: str, raw: tuple[list[int], list[dict[str, Any]]]
) -> tuple[ChannelColumns, tuple[str, ...]]:
    messages = raw[1]
    position = _field_array(path, topic, messages, "position", None)
    if position is None:
        raise InputError(str(path), f"channel {topic!r}: messages have no 'position' array")
    n_joints = position.shape[1]
    names = _joint_names(path, topic, messages, n_joints)
    columns = joint_columns("position", position)
    for field in JOINT_STATES.fields[1:]:
        values = _field_array(path, topic, messages, field.name, n_joints)
        if values is not None:
            columns.update(joint_columns(field.column, values))
    return ChannelColumns(np.asarray(raw[0], dtype=np.int64), columns), names


def _joint_names(path: Path, topic: str, messages: list[dict[str, Any]], n_joints: int) -> tuple[str, ...]:
    first = messages[0].get("name") or []
    if any((message.get("name") or []) != first for message in messages):
        raise InputError(str(path), f"channel {topic!r}: joint names change between messages")
    if first and len(first) != n_joints:
        raise InputError(
            str(path), f"channel {topic!r}: inconsistent array lengths ({len(first)} names, {n_joints} positions)"
        )
    return tuple(str(name) for name in first)


def _decode_array_channel(
    path: Path, topic: str, spec: ChannelSpec, raw: tuple[list[int], list[dict[str, Any]]], n_joints: int
) -> ChannelColumns:
    messages = raw[1]
    columns: dict[str, np.ndarray] = {}
    for field in spec.fields:
        values = _field_array(path, topic, messages, field.name, n_joints)
        if values is not None:
            columns.update(joint_columns(field.column, values))
    return ChannelColumns(np.asarray(raw[0], dtype=np.int64), columns)


def _decode_adaptation(path: Path, topic: str, raw: tuple[list[int], list[dict[str, Any]]]) -> ChannelColumns:
    messages = raw[1]
    names = list(messages[0])
    if any(list(message) != names for message in messages):
        raise InputError(str(path), f"channel {topic!r}: the fields change between messages")
    try:
        values = np.array([list(message.values()) for message in messages], dtype=np.float64).reshape(len(messages), -1)
    except (TypeError, ValueError) as error:
        raise InputError(str(path), f"channel {topic!r}: values are not numbers") from error
    columns = {ADAPTATION_PREFIX + name: np.ascontiguousarray(values[:, i]) for i, name in enumerate(names)}
    return ChannelColumns(np.asarray(raw[0], dtype=np.int64), columns)


def _field_array(
    path: Path, topic: str, messages: list[dict[str, Any]], field: str, n_joints: int | None
) -> np.ndarray | None:
    """The per-joint array ``field`` of every message, (messages, joints); None if absent/empty.

    A field missing or empty in every message is absent. Otherwise every message must hold
    ``n_joints`` numbers (or null, read as NaN).
    """
    values = [message.get(field) for message in messages]
    if all(not value for value in values):
        return None
    lengths = {len(value) if isinstance(value, list) else -1 for value in values}
    if -1 in lengths:
        raise InputError(str(path), f"channel {topic!r}: field {field!r} is not an array in every message")
    expected = n_joints if n_joints is not None else next(iter(lengths))
    if lengths != {expected}:
        found = ", ".join(str(length) for length in sorted(lengths))
        raise InputError(
            str(path),
            f"channel {topic!r}: inconsistent array lengths in {field!r} ({found} values; expected {expected})",
        )
    try:
        return np.array(values, dtype=np.float64).reshape(len(values), expected)
    except (TypeError, ValueError) as error:
        raise InputError(str(path), f"channel {topic!r}: field {field!r} holds values that are not numbers") from error


def _default_joint_names(frame: pl.DataFrame) -> tuple[str, ...]:
    n_joints = sum(1 for column in frame.columns if column.startswith("position_"))
    return tuple(f"joint{j + 1}" for j in range(n_joints))


# ----------------------------------------------------------------------------------------------
# The frame


def assemble_frame(base: ChannelColumns, others: Sequence[ChannelColumns]) -> pl.DataFrame:
    """One row per ``base`` (joint-state) sample, sorted by time; other channels aligned to it.

    A channel sampled at the same instants is attached as is; otherwise it is aligned with an
    as-of join (the latest sample at or before each row, null before its first sample).
    ``time`` [s] counts from the first base sample. Error columns are computed from the
    reference when no ``/tracking_error`` channel gave them.
    """
    import polars as pl

    base = _sorted_by_time(base)
    frame = pl.DataFrame({_TIME_KEY: base.log_time, **base.columns})
    for channel in map(_sorted_by_time, others):
        if np.array_equal(channel.log_time, base.log_time):
            frame = frame.with_columns(pl.Series(name, values) for name, values in channel.columns.items())
        else:
            right = pl.DataFrame({_TIME_KEY: channel.log_time, **channel.columns})
            frame = frame.join_asof(right, on=_TIME_KEY, strategy="backward")
    return _finish_frame(frame, base.log_time)


def _finish_frame(frame: pl.DataFrame, log_time: np.ndarray) -> pl.DataFrame:
    """Add the derived error columns, order the columns, and turn ``_log_time`` into ``time``."""
    import polars as pl

    frame = _with_applied_torque(_with_tracking_error(frame))
    # numpy's division is correctly rounded (1_000_000 ns -> 0.001 exactly as a literal would be)
    start = log_time[0] if len(log_time) else 0
    time = pl.Series("time", (log_time - start) / NANOSECONDS, dtype=pl.Float64)
    return frame.select(*_ordered_columns(frame.columns)).insert_column(0, time)


def _sorted_by_time(channel: ChannelColumns) -> ChannelColumns:
    if np.all(channel.log_time[1:] >= channel.log_time[:-1]):
        return channel
    order = np.argsort(channel.log_time, kind="stable")
    return ChannelColumns(channel.log_time[order], {name: values[order] for name, values in channel.columns.items()})


def _with_tracking_error(frame: pl.DataFrame) -> pl.DataFrame:
    import polars as pl

    additions = []
    for quantity in ("position", "velocity"):
        j = 1
        while f"{quantity}_{j}" in frame.columns:
            error, reference = f"error_{quantity}_{j}", f"ref_{quantity}_{j}"
            if error not in frame.columns and reference in frame.columns:
                additions.append((pl.col(reference) - pl.col(f"{quantity}_{j}")).alias(error))
            j += 1
    return frame.with_columns(additions) if additions else frame


def _with_applied_torque(frame: pl.DataFrame) -> pl.DataFrame:
    """``control_applied_j`` = ``effort_j`` (the torque at the joint) when ``/control`` lacks it."""
    import polars as pl

    if "control_desired_1" not in frame.columns or "control_applied_1" in frame.columns:
        return frame
    n_joints = sum(1 for column in frame.columns if column.startswith("effort_"))
    return frame.with_columns(pl.col(f"effort_{j}").alias(f"control_applied_{j}") for j in range(1, n_joints + 1))


_COLUMN_ORDER = (
    "position_",
    "velocity_",
    "effort_",
    "ref_position_",
    "ref_velocity_",
    "ref_acceleration_",
    "error_position_",
    "error_velocity_",
    "control_desired_",
    "control_commanded_",
    "control_applied_",
    "disturbance_",
    ADAPTATION_PREFIX,
)


def _ordered_columns(columns: Sequence[str]) -> list[str]:
    """Data columns grouped in :data:`_COLUMN_ORDER` (joint order kept within a group)."""
    ordered: list[str] = []
    for prefix in _COLUMN_ORDER:
        ordered.extend(c for c in columns if c.startswith(prefix) and _group_of(c) == prefix)
    return ordered


def _group_of(column: str) -> str | None:
    if column.startswith(ADAPTATION_PREFIX):
        return ADAPTATION_PREFIX
    stem, _, joint = column.rpartition("_")
    return f"{stem}_" if joint.isdigit() else None
