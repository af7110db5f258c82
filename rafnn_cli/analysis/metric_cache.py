"""Metrics of a log kept by the hash of what they depend on, so a reused log is not measured again.

A record's key is the sha256 of the code version (the source of the metrics, of τ* and of the log
reader that builds the frame, rafnn's, numpy's and polars' versions), the log file's own sha256
(its bytes, whatever its name), the :class:`MetricsSettings` and the metric names asked for
(None: all). The same key means the same frame measured the same way, so the values kept under it
are the ones a new measurement gives, bit for bit (floats are kept as ``float.hex``). Another
log, setting, name list or code version gives another key: a stale value is never used.

One file per record, ``<cache>/<key>.json``: ``{"format", "key", "sha256", "metrics"}``, where
``metrics`` is a list of ``[name, value]`` in the order computed. A file is used only when it
parses, names its key and its metrics match its sha256; anything else is measured again and the
file rewritten (atomically). Nothing here deletes a file.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rafnn_cli._kept_json import KeptJson, compact_json_sha256
from rafnn_cli.analysis.metrics import MetricsSettings

CACHE_FORMAT = "rafnn.metrics-cache/1"
FOLDER = "metrics"
"""Under a run store's root: the kept metrics (beside ``<case>/`` folders and ``figures/``)."""

Metrics = dict[str, float | list[float]]
IDEAL_TORQUE_SOURCES = ("rafnn_cli.sim.ideal_torque", "rafnn_cli.sim.arm", "rafnn_cli.sim.signals")


@functools.cache
def code_version() -> str:
    """What a log's metrics depend on besides its bytes and the settings."""
    import numpy
    import polars

    from rafnn_cli import __version__
    from rafnn_cli.analysis import metrics
    from rafnn_cli.logs import columns, runlog

    sources = hashlib.sha256()
    for module in (metrics, runlog, columns):
        sources.update(Path(str(module.__file__)).read_bytes())
    for name in IDEAL_TORQUE_SOURCES:  # τ*, which the excess torque variation subtracts (not imported here)
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None
        sources.update(Path(spec.origin).read_bytes())
    versions = f"rafnn {__version__} numpy {numpy.__version__} polars {polars.__version__}"
    return f"{CACHE_FORMAT} {versions} sources {sources.hexdigest()}"


def file_sha256(path: Path) -> str:
    with Path(path).open("rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def _setting(value: Any) -> Any:
    return float.hex(value) if isinstance(value, float) else value


def metrics_key(log_sha256: str, settings: MetricsSettings, names: Sequence[str] | None) -> str:
    """The sha256 of the code version, the log's bytes (by their hash), the settings and the names."""
    described = {
        "log": log_sha256,
        "settings": {item.name: _setting(getattr(settings, item.name)) for item in dataclasses.fields(settings)},
        "names": None if names is None else list(names),
    }
    text = code_version() + "\n" + json.dumps(described, sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _encode(value: Any) -> Any:
    """A metric value as JSON that gives it back exactly (None when it is of no kind kept here)."""
    if isinstance(value, float):  # numpy's float64 included
        return ["f", float.hex(float(value))]
    if isinstance(value, list) and all(isinstance(item, float) for item in value):
        return ["fs", [float.hex(float(item)) for item in value]]
    return None


def _decode(value: Any) -> float | list[float]:
    kind, data = value
    if kind == "f":
        return float.fromhex(data)
    if kind == "fs":
        return [float.fromhex(item) for item in data]
    raise ValueError(f"unknown kind {kind!r}")


_KEPT = KeptJson(CACHE_FORMAT, key_field="key", body_field="metrics", body_type=list, digest=compact_json_sha256)


def cache_file(cache: Path, key: str) -> Path:
    return cache / f"{key}.json"


def read_metrics(cache: Path, key: str) -> Metrics | None:
    """The metrics kept under ``key``, or None when there are none or the file does not verify."""
    pairs = _KEPT.read(cache_file(cache, key), key)
    if pairs is None:
        return None
    try:
        return {str(name): _decode(value) for name, value in pairs}
    except (ValueError, TypeError):
        return None


def write_metrics(cache: Path, key: str, computed: Metrics) -> None:
    """Keep ``computed`` under ``key`` (written to a temporary name, then renamed); a value of a
    kind this file cannot give back exactly is not kept at all (it is measured every time)."""
    pairs = [[name, _encode(value)] for name, value in computed.items()]
    if any(encoded is None for _, encoded in pairs):
        return
    _KEPT.write(cache_file(cache, key), key, pairs)
