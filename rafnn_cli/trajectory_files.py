"""A joint trajectory read from a file, for a case's ``[reference] kind = "file"``.

Two formats, told apart by the file's suffix:

- CSV (``.csv``): a header row ``time`` and one column per joint name (the robot's joints, any
  order, no other column), then one row per sample: time [s] and positions [rad];
- MCAP (``.mcap``, e.g. a ``ros2 bag``): the ``sensor_msgs/msg/JointState`` messages of one topic
  (CDR or JSON encoded); each message's header stamp is its time (its log time when the stamps are
  all zero), its ``name`` array says which position is which (other joints are ignored).

Times must increase strictly; they are shifted so that the first sample is at t = 0. At least two
samples, every value finite. The mcap library reads the file (here, not in the numeric core,
which only gets the samples). Every failure is one :class:`~rafnn_cli.errors.InputError` naming the
file and what is wrong.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from rafnn_cli.errors import InputError

DEFAULT_TOPIC = "/joint_states"
JOINT_STATE = "sensor_msgs/msg/JointState"


def read_trajectory(
    path: Path, joint_names: Sequence[str], topic: str = DEFAULT_TOPIC
) -> tuple[np.ndarray, np.ndarray]:
    """(time (k,) from 0 [s], position (k, joints) [rad]) of the trajectory in ``path``."""
    if not path.is_file():
        raise InputError(str(path), "trajectory file not found")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        time, position = _read_csv(path, joint_names)
    elif suffix == ".mcap":
        time, position = _read_mcap(path, joint_names, topic)
    else:
        raise InputError(str(path), f"a trajectory file is .csv or .mcap (got {path.suffix or 'no suffix'!r})")
    return _checked(path, time, position)


def _checked(path: Path, time: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if time.shape[0] < 2:
        raise InputError(str(path), f"a trajectory needs at least 2 samples (got {time.shape[0]})")
    if not (np.all(np.isfinite(time)) and np.all(np.isfinite(position))):
        row = int(np.flatnonzero(~(np.isfinite(time) & np.all(np.isfinite(position), axis=1)))[0])
        raise InputError(str(path), f"sample {row + 1} is not finite")
    steps = np.diff(time)
    if np.any(steps <= 0.0):
        row = int(np.flatnonzero(steps <= 0.0)[0])
        raise InputError(
            str(path), f"times must increase (sample {row + 2} at {time[row + 1]:g} s follows {time[row]:g} s)"
        )
    return time - time[0], position


def _read_csv(path: Path, joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:  # a byte-order mark is not a column name
            rows = [row for row in csv.reader(handle) if row and any(cell.strip() for cell in row)]
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise InputError(str(path), f"cannot read the CSV ({error})") from None
    if not rows:
        raise InputError(str(path), "empty file: a header row 'time,<joint names>' is expected")
    header = [cell.strip() for cell in rows[0]]
    wanted = ["time", *joint_names]
    missing = [name for name in wanted if name not in header]
    if missing:
        raise InputError(str(path), f"no column {missing[0]!r} (the header is {','.join(header)})")
    unknown = [name for name in header if name not in wanted]
    if unknown:
        raise InputError(str(path), f"unknown column {unknown[0]!r} (expected time and {', '.join(joint_names)})")
    if len(set(header)) != len(header):
        raise InputError(str(path), "a column name appears twice in the header")
    columns = [header.index(name) for name in wanted]
    values = np.empty((len(rows) - 1, len(wanted)))
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InputError(str(path), f"line {number}: {len(row)} values for {len(header)} columns")
        for out, column in enumerate(columns):
            try:
                values[number - 2, out] = float(row[column])
            except ValueError:
                raise InputError(
                    str(path), f"line {number}: {header[column]} is not a number ({row[column]!r})"
                ) from None
    return values[:, 0], values[:, 1:]


def _read_mcap(path: Path, joint_names: Sequence[str], topic: str) -> tuple[np.ndarray, np.ndarray]:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    stamps: list[float] = []
    log_times: list[float] = []
    rows: list[list[float]] = []
    seen_topics: set[str] = set()
    try:
        with path.open("rb") as handle:
            reader = make_reader(handle)
            decoders: dict[int, Any] = {}
            for schema, channel, message in reader.iter_messages():
                seen_topics.add(channel.topic)
                if channel.topic != topic:
                    continue
                state, stamp = _joint_state(path, topic, schema, channel.message_encoding, message.data, decoders)
                rows.append(_positions(path, topic, state, joint_names, len(rows) + 1))
                stamps.append(stamp)
                log_times.append(message.log_time * 1e-9)
    except (McapError, OSError, ValueError, EOFError) as error:
        raise InputError(str(path), f"not a readable MCAP file ({error})") from None
    if not rows:
        known = ", ".join(sorted(seen_topics)) or "none"
        raise InputError(str(path), f"no message on topic {topic!r} (topics: {known})")
    time = np.asarray(stamps if any(stamps) else log_times, dtype=np.float64)
    return time, np.asarray(rows, dtype=np.float64)


def _joint_state(
    path: Path, topic: str, schema: Any, encoding: str, data: bytes, decoders: dict[int, Any]
) -> tuple[dict[str, Any], float]:
    """A JointState message as a dict (name, position) and its header stamp [s] (0 when absent)."""
    name = schema.name if schema is not None else ""
    if name != JOINT_STATE:
        raise InputError(str(path), f"topic {topic!r} carries {name or 'untyped'!r}, not {JOINT_STATE}")
    if encoding == "cdr":
        decoder = decoders.get(schema.id)
        if decoder is None:
            from mcap_ros2.decoder import DecoderFactory

            decoder = DecoderFactory().decoder_for("cdr", schema)
            if decoder is None:  # pragma: no cover (the factory handles every ros2msg schema)
                raise InputError(str(path), f"topic {topic!r}: cannot decode its CDR schema {name!r}")
            decoders[schema.id] = decoder
        try:
            message = decoder(data)
        except Exception as error:  # a malformed payload: whatever the CDR library raises
            raise InputError(str(path), f"topic {topic!r}: a CDR message does not decode ({error})") from None
        stamp = message.header.stamp
        return {"name": list(message.name), "position": list(message.position)}, stamp.sec + 1e-9 * stamp.nanosec
    if encoding == "json":
        try:
            decoded = orjson.loads(data)
        except orjson.JSONDecodeError as error:
            raise InputError(str(path), f"topic {topic!r}: a message is not valid JSON ({error})") from None
        stamp = (decoded.get("header") or {}).get("stamp") or {}
        seconds = float(stamp.get("sec", 0)) + 1e-9 * float(stamp.get("nanosec", 0))
        return decoded, seconds
    raise InputError(str(path), f"topic {topic!r}: message encoding {encoding!r} is not read (cdr or json)")


def _positions(path: Path, topic: str, state: dict[str, Any], joint_names: Sequence[str], number: int) -> list[float]:
    names = [str(name) for name in state.get("name") or []]
    position = state.get("position") or []
    if len(names) != len(position):
        raise InputError(
            str(path), f"topic {topic!r}, message {number}: {len(names)} names for {len(position)} positions"
        )
    missing = [name for name in joint_names if name not in names]
    if missing:
        raise InputError(
            str(path), f"topic {topic!r}, message {number}: no joint {missing[0]!r} (has {', '.join(names)})"
        )
    values = [float(position[names.index(name)]) for name in joint_names]
    if not all(math.isfinite(value) for value in values):
        raise InputError(str(path), f"topic {topic!r}, message {number}: a position is not finite")
    return values
