"""Run ⇄ MCAP log, and log → polars frame.

A run log is an MCAP file of JSON messages with JSON-Schema schemas (Foxglove can plot
``/joint_states.position[0]``), one message per channel and control sample, ``log_time`` =
``publish_time`` = simulated time [ns]. ``docs/log-schema.md`` describes every channel, field,
unit, the metadata record ``rafnn.run`` and the frame's columns.

The messages are the record. Next to them the writer stores the frame they decode into as an
Arrow IPC attachment (:data:`FRAME_ATTACHMENT`), so reading a log of this tool back is a few
milliseconds instead of decoding 60 000 JSON messages; it is built by the same code from the
same values as the messages and used only when it agrees with the summary's message counts.

Any log with a ``/joint_states`` channel in the ROS ``sensor_msgs/JointState`` shape (JSON
encoded) reads into the same frame: the reference topic is configurable and aligned to the
joint states by time (the latest reference at or before each joint state).

Polars is imported only by the functions that build frames, so ``read_log_metadata`` stays cheap.
"""

from __future__ import annotations

import gc
import io
import struct
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
import orjson
from mcap.exceptions import InvalidMagic, McapError
from mcap.reader import McapReader, make_reader
from mcap.records import (
    Channel,
)
from mcap.summary import Summary
from mcap.writer import LIBRARY_IDENTIFIER

from rafnn_cli import provenance
from rafnn_cli._atomic import write_atomically
from rafnn_cli.errors import InputError
from rafnn_cli.logs._mcap_bulk import MESSAGE_ENCODING, LogContents, TopicContents, encode_mcap
from rafnn_cli.logs.channels import (  # the channel model is the frame's: one definition of both
    ADAPTATION_PREFIX,
    ADAPTATION_TOPIC,
    ARRAY_CHANNELS,
    JOINT_STATES,
    JOINT_STATES_TOPIC,
    REFERENCE,
    REFERENCE_TOPIC,
    ChannelSpec,
    channel_arrays,
    joint_columns,
)

if TYPE_CHECKING:
    import polars as pl

    from rafnn_cli.sim.specs import Run

LOG_FORMAT = "rafnn.runlog/1"
METADATA_NAME = "rafnn.run"
JSON_KEYS = "json_keys"  # metadata key listing the keys whose values are JSON-encoded
FRAME_ATTACHMENT = "rafnn.frame.arrow"
FRAME_MEDIA_TYPE = "application/vnd.apache.arrow.file"
NANOSECONDS = 1_000_000_000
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


def write_run_log(path: Path, run: Run, metadata: Mapping[str, Any]) -> Path:
    """Write ``run`` to the MCAP log ``path``, atomically; returns ``path``.

    ``metadata`` (case, controller, gains, seed, config hash, ...) goes into the ``rafnn.run``
    record together with package versions and git commit (unless given) and the run's
    status, failure, failure time, joint and adaptation names. Non-string values are stored
    JSON-encoded. The same run and metadata give a byte-identical file. Parent directories are
    created; an unwritable location raises :class:`InputError`. Non-finite values are written
    as JSON ``null`` and read back as NaN.
    """
    path = Path(path)
    write_atomically(path, lambda stream: encode_run_log(stream, run, metadata), where=str(path))
    return path


def encode_run_log(stream: IO[bytes], run: Run, metadata: Mapping[str, Any]) -> None:
    """Write the MCAP bytes of ``run``'s log to ``stream`` (see :func:`write_run_log`)."""
    with _garbage_collection_paused():
        encode_mcap(stream, run_log_contents(run, metadata))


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


def run_log_contents(run: Run, metadata: Mapping[str, Any]) -> LogContents:
    """The channels, messages, metadata record and columnar copy of ``run``'s log."""
    channels = run_channel_columns(run)
    base = channels[JOINT_STATES_TOPIC]
    frame = assemble_frame(base, [columns for topic, columns in channels.items() if topic != JOINT_STATES_TOPIC])
    payloads = _run_payloads(run, base.log_time)
    schemas = {spec.topic: (spec.schema_name, channel_schema(spec)) for spec in ARRAY_CHANNELS}
    schemas[ADAPTATION_TOPIC] = (ADAPTATION_SCHEMA_NAME, adaptation_schema(run.adaptation_names))
    topics = tuple(
        TopicContents(topic, schemas[topic][0], orjson.dumps(schemas[topic][1]), messages)
        for topic, messages in payloads.items()
    )
    library = f"rafnn {provenance.package_versions()['rafnn']}; {LIBRARY_IDENTIFIER}"
    return LogContents(
        log_time=base.log_time.tolist(),
        topics=topics,
        metadata_name=METADATA_NAME,
        metadata=run_metadata_record(run, metadata),
        attachment_name=FRAME_ATTACHMENT,
        attachment_media_type=FRAME_MEDIA_TYPE,
        attachment=_frame_to_ipc(frame),
        library=library,
    )


def run_metadata_record(run: Run, metadata: Mapping[str, Any]) -> dict[str, str]:
    """The ``rafnn.run`` metadata record (map<string, string>) for ``run`` and the caller's keys."""
    if JSON_KEYS in metadata:
        raise ValueError(f"metadata key {JSON_KEYS!r} is reserved")
    values: dict[str, Any] = dict(metadata)
    values.setdefault("versions", provenance.package_versions())
    values.setdefault("git_commit", provenance.git_commit())
    values.update(
        log_format=LOG_FORMAT,
        status=run.status,
        failure=run.failure,
        failure_time=run.failure_time,
        joint_names=list(run.joint_names),
        adaptation_names=list(run.adaptation_names),
        samples=len(run.time),
    )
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


def run_channel_columns(run: Run) -> dict[str, ChannelColumns]:
    """The run as the reader will decode it from the messages: topic → times and columns.

    Non-finite values become NaN (JSON has no NaN: they are written as null, read as NaN).
    """
    log_time = nanoseconds(run.time)
    arrays = channel_arrays(run)
    channels: dict[str, ChannelColumns] = {}
    for spec in ARRAY_CHANNELS:
        columns: dict[str, np.ndarray] = {}
        for field, values in zip(spec.fields, arrays[spec.topic], strict=True):
            columns.update(joint_columns(field.column, _as_json_values(values)))
        channels[spec.topic] = ChannelColumns(log_time, columns)
    if run.adaptation_names:
        adaptation = _as_json_values(run.adaptation)
        columns = {ADAPTATION_PREFIX + name: adaptation[:, i] for i, name in enumerate(run.adaptation_names)}
        channels[ADAPTATION_TOPIC] = ChannelColumns(log_time, columns)
    return channels


def nanoseconds(time: np.ndarray) -> np.ndarray:
    """Times [s] → integer nanoseconds (rounded), int64."""
    return np.rint(np.asarray(time, dtype=np.float64) * NANOSECONDS).astype(np.int64)


def _as_json_values(values: np.ndarray) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    return np.where(np.isfinite(array), array, np.nan)


def _run_payloads(run: Run, log_time: np.ndarray) -> dict[str, list[bytes]]:
    """Topic → the JSON payload of each sample's message (topics in channel order)."""
    payloads = {JOINT_STATES_TOPIC: _joint_state_payloads(run, log_time)}
    arrays = channel_arrays(run)
    for spec in ARRAY_CHANNELS[1:]:
        names = [field.name for field in spec.fields]
        rows = zip(*(np.asarray(a, dtype=np.float64).tolist() for a in arrays[spec.topic]), strict=True)
        payloads[spec.topic] = [orjson.dumps(dict(zip(names, row, strict=True))) for row in rows]
    if run.adaptation_names:
        names = list(run.adaptation_names)
        payloads[ADAPTATION_TOPIC] = [
            orjson.dumps(dict(zip(names, row, strict=True))) for row in np.asarray(run.adaptation).tolist()
        ]
    return payloads


def _joint_state_payloads(run: Run, log_time: np.ndarray) -> list[bytes]:
    names = list(run.joint_names)
    seconds, nanos = np.divmod(log_time, NANOSECONDS)
    rows = zip(
        seconds.tolist(),
        nanos.tolist(),
        np.asarray(run.position, dtype=np.float64).tolist(),
        np.asarray(run.velocity, dtype=np.float64).tolist(),
        np.asarray(run.applied, dtype=np.float64).tolist(),
        strict=True,
    )
    return [
        orjson.dumps(
            {
                "header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": ""},
                "name": names,
                "position": position,
                "velocity": velocity,
                "effort": effort,
            }
        )
        for sec, nsec, position, velocity, effort in rows
    ]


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
            "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}},
            "description": "simulated time",
        },
        "frame_id": {"type": "string"},
    },
}


def _frame_to_ipc(frame: pl.DataFrame) -> bytes:
    buffer = io.BytesIO()
    frame.write_ipc(buffer, compression="uncompressed")
    return buffer.getvalue()


# ----------------------------------------------------------------------------------------------
# Reading


def read_log_metadata(path: Path) -> dict[str, Any]:
    """The decoded ``rafnn.run`` record of the log at ``path`` (empty if it has none).

    Reads only the summary and the metadata record, not the messages.
    """
    path = Path(path)
    with _open_log(path) as (reader, _summary):
        return _read_metadata(path, reader)


def read_run_log(
    path: Path,
    *,
    joint_states_topic: str = JOINT_STATES_TOPIC,
    reference_topic: str = REFERENCE_TOPIC,
    use_columnar: bool = True,
) -> RunLog:
    """Read the log at ``path`` into a :class:`RunLog` (one frame row per joint-state message).

    Columns (j = 1..n): ``time`` [s] from the first joint state; ``position_j``,
    ``velocity_j``, ``effort_j``; ``ref_position_j``, ``ref_velocity_j``,
    ``ref_acceleration_j``; ``error_position_j``, ``error_velocity_j`` (from
    ``/tracking_error``, else computed from the reference); ``control_desired_j``,
    ``control_commanded_j``, ``control_applied_j``; ``disturbance_j``; ``adaptation.<name>``.
    Columns of absent channels or fields are absent. Other channels are aligned to the joint
    states by time (the latest at or before each row). ``use_columnar=False`` decodes the
    messages even when the log carries the columnar copy. Problems raise :class:`InputError`.
    """
    path = Path(path)
    with _open_log(path) as (reader, summary), _garbage_collection_paused():
        metadata = _read_metadata(path, reader)
        channels = _channels(path, reader, summary)
        topics = tuple(sorted({channel.topic for channel in channels.values()}))
        if joint_states_topic not in topics:
            listed = ", ".join(topics) or "none"
            raise InputError(str(path), f"no {joint_states_topic!r} channel (topics: {listed})")
        frame = None
        if use_columnar and (joint_states_topic, reference_topic) == (JOINT_STATES_TOPIC, REFERENCE_TOPIC):
            frame = _read_columnar_frame(reader, summary, channels)
        if frame is None:
            frame, names = _read_message_frame(path, reader, channels, joint_states_topic, reference_topic)
        else:
            names = tuple(metadata.get("joint_names", ()))
    joint_names = names or _default_joint_names(frame)
    return RunLog(path=path, frame=frame, metadata=metadata, joint_names=joint_names, topics=topics)


@contextmanager
def _open_log(path: Path) -> Iterator[tuple[McapReader, Summary | None]]:
    try:
        stream = path.open("rb")
    except FileNotFoundError as error:
        raise InputError(str(path), "no such file") from error
    except OSError as error:
        raise InputError(str(path), f"cannot open: {error.strerror or error}") from error
    with stream:
        try:
            reader = make_reader(stream, validate_crcs=True)
        except (InvalidMagic, McapError, struct.error, EOFError) as error:
            raise InputError(str(path), "not an MCAP file") from error
        try:
            summary = reader.get_summary()
        except (McapError, struct.error, EOFError, OSError, ValueError) as error:
            raise InputError(str(path), "truncated or damaged MCAP file (no valid footer)") from error
        try:
            yield reader, summary
        except (McapError, struct.error, EOFError, RuntimeError) as error:
            raise InputError(str(path), f"cannot read the MCAP data: {error}") from error


def _read_metadata(path: Path, reader: McapReader) -> dict[str, Any]:
    try:
        records = [record for record in reader.iter_metadata() if record.name == METADATA_NAME]
    except (McapError, struct.error, EOFError, ValueError) as error:
        raise InputError(str(path), f"damaged MCAP metadata: {error}") from error
    if not records:
        return {}
    try:
        return decode_metadata(records[-1].metadata)
    except orjson.JSONDecodeError as error:
        raise InputError(str(path), f"metadata {METADATA_NAME!r} holds invalid JSON: {error}") from error


def _channels(path: Path, reader: McapReader, summary: Summary | None) -> dict[int, Channel]:
    if summary is not None:
        return dict(summary.channels)
    # A log without a summary section (valid, e.g. written by a streaming recorder): scan it.
    return {channel.id: channel for _schema, channel, _message in reader.iter_messages(log_time_order=False)}


def _read_columnar_frame(
    reader: McapReader, summary: Summary | None, channels: Mapping[int, Channel]
) -> pl.DataFrame | None:
    """The attached frame, if the log has one that agrees with its messages' counts and times."""
    if summary is None or summary.statistics is None:
        return None
    if not any(index.name == FRAME_ATTACHMENT for index in summary.attachment_indexes):
        return None
    import polars as pl

    attachment = next(a for a in reader.iter_attachments() if a.name == FRAME_ATTACHMENT)
    frame = pl.read_ipc(io.BytesIO(attachment.data))
    joint_state_ids = [cid for cid, channel in channels.items() if channel.topic == JOINT_STATES_TOPIC]
    expected_rows = sum(summary.statistics.channel_message_counts.get(cid, 0) for cid in joint_state_ids)
    if expected_rows == 0 or frame.height != expected_rows or "time" not in frame.columns:
        return None
    return frame


def _read_message_frame(
    path: Path,
    reader: McapReader,
    channels: Mapping[int, Channel],
    joint_states_topic: str,
    reference_topic: str,
) -> tuple[pl.DataFrame, tuple[str, ...]]:
    specs = {joint_states_topic: JOINT_STATES, reference_topic: REFERENCE}
    for spec in ARRAY_CHANNELS[2:]:
        specs.setdefault(spec.topic, spec)
    wanted = [topic for topic in [*specs, ADAPTATION_TOPIC] if any(c.topic == topic for c in channels.values())]
    for channel in channels.values():
        if channel.topic in wanted and channel.message_encoding != MESSAGE_ENCODING:
            raise InputError(
                str(path),
                f"channel {channel.topic!r} has message encoding {channel.message_encoding!r}; only JSON is read",
            )
    raw = _collect_messages(reader, wanted)
    if not raw[joint_states_topic][0]:
        raise InputError(str(path), f"channel {joint_states_topic!r} has no messages")
    base, names = _decode_joint_states(path, joint_states_topic, raw[joint_states_topic])
    n_joints = sum(1 for column in base.columns if column.startswith("position_"))
    others: list[ChannelColumns] = []
    for topic in wanted:
        if topic == joint_states_topic or not raw[topic][0]:
            continue
        if topic == ADAPTATION_TOPIC:
            others.append(_decode_adaptation(path, topic, raw[topic]))
        else:
            others.append(_decode_array_channel(path, topic, specs[topic], raw[topic], n_joints))
    return assemble_frame(base, others), names


def _collect_messages(reader: McapReader, topics: Sequence[str]) -> dict[str, tuple[list[int], list[bytes]]]:
    """Topic → (log times, payloads), in file order."""
    collected: dict[str, tuple[list[int], list[bytes]]] = {topic: ([], []) for topic in topics}
    for _schema, channel, message in reader.iter_messages(topics=list(topics), log_time_order=False):
        times, payloads = collected[channel.topic]
        times.append(message.log_time)
        payloads.append(message.data)
    return collected


def _decode_payloads(path: Path, topic: str, payloads: list[bytes]) -> list[Any]:
    try:
        messages = orjson.loads(b"[" + b",".join(payloads) + b"]")
    except orjson.JSONDecodeError as error:
        raise InputError(str(path), f"channel {topic!r}: a message is not valid JSON ({error})") from error
    if not all(isinstance(message, dict) for message in messages):
        raise InputError(str(path), f"channel {topic!r}: a message is not a JSON object")
    return messages


def _decode_joint_states(
    path: Path, topic: str, raw: tuple[list[int], list[bytes]]
) -> tuple[ChannelColumns, tuple[str, ...]]:
    messages = _decode_payloads(path, topic, raw[1])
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
    path: Path, topic: str, spec: ChannelSpec, raw: tuple[list[int], list[bytes]], n_joints: int
) -> ChannelColumns:
    messages = _decode_payloads(path, topic, raw[1])
    columns: dict[str, np.ndarray] = {}
    for field in spec.fields:
        values = _field_array(path, topic, messages, field.name, n_joints)
        if values is not None:
            columns.update(joint_columns(field.column, values))
    return ChannelColumns(np.asarray(raw[0], dtype=np.int64), columns)


def _decode_adaptation(path: Path, topic: str, raw: tuple[list[int], list[bytes]]) -> ChannelColumns:
    messages = _decode_payloads(path, topic, raw[1])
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
    frame = _with_tracking_error(frame)
    # numpy's division is correctly rounded (1_000_000 ns -> 0.001 exactly as a literal would be)
    start = base.log_time[0] if len(base.log_time) else 0
    time = pl.Series("time", (base.log_time - start) / NANOSECONDS, dtype=pl.Float64)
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
