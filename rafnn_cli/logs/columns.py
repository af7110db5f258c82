"""The columnar copy's format: 8-byte columns, byte-shuffled, one zstd frame (small and fast).

Arrow IPC with zstd stores a 10-s run's 40 float64 columns in 2.75 MB; shuffling the bytes first
(byte 0 of every value of a column, then byte 1, ..., as Blosc and Parquet's BYTE_STREAM_SPLIT
do) lets zstd see the slowly changing sign/exponent bytes together: 1.78 MB (measured on the
disturbance case under RAFNN). The layout, so any tool can read it with numpy and zstd:

    u32 little-endian  header length H
    H bytes            JSON header {"format": "rafnn.columns/1", "rows": n,
                                    "columns": [[name, "<f8" | "<i8"], ...]}
    the rest           one zstd frame of, per column in header order, its n values'
                       byte 0s, byte 1s, ..., byte 7s (little-endian values)
"""

from __future__ import annotations

import struct

import numpy as np
import orjson
import zstandard

FORMAT = "rafnn.columns/1"
MEDIA_TYPE = "application/x-rafnn-columns"
_DTYPES = {"<f8": np.dtype("<f8"), "<i8": np.dtype("<i8")}
_LENGTH = struct.Struct("<I")


class ColumnsFormatError(ValueError):
    """The bytes are not a columnar copy this reader knows."""


def encode_columns(columns: dict[str, np.ndarray], level: int = 3) -> bytes:
    """``columns`` (name → 1-D float64 or int64 arrays of one length) as the format above."""
    rows = len(next(iter(columns.values()))) if columns else 0
    header: list[list[str]] = []
    planes = np.empty((len(columns), 8, rows), dtype=np.uint8)
    for index, (name, values) in enumerate(columns.items()):
        array = np.asarray(values)
        dtype = "<i8" if array.dtype.kind in "iu" else "<f8"
        array = np.ascontiguousarray(array, dtype=_DTYPES[dtype])
        if array.shape != (rows,):
            raise ValueError(f"column {name!r} has shape {array.shape}, expected ({rows},)")
        planes[index] = array.view(np.uint8).reshape(rows, 8).T
        header.append([name, dtype])
    head = orjson.dumps({"format": FORMAT, "rows": rows, "columns": header})
    return _LENGTH.pack(len(head)) + head + zstandard.ZstdCompressor(level=level).compress(planes.data)


def decode_columns(data: bytes) -> dict[str, np.ndarray]:
    """Inverse of :func:`encode_columns`; raises :class:`ColumnsFormatError` on anything else."""
    try:
        (length,) = _LENGTH.unpack_from(data)
        header = orjson.loads(data[4 : 4 + length])
        if header.get("format") != FORMAT:
            raise ColumnsFormatError(f"not {FORMAT}")
        rows = int(header["rows"])
        names = [(str(name), _DTYPES[dtype]) for name, dtype in header["columns"]]
        body = zstandard.ZstdDecompressor().decompress(data[4 + length :], max_output_size=len(names) * 8 * rows)
    except (struct.error, orjson.JSONDecodeError, KeyError, TypeError, ValueError, zstandard.ZstdError) as error:
        if isinstance(error, ColumnsFormatError):
            raise
        raise ColumnsFormatError(str(error)) from None
    if len(body) != len(names) * 8 * rows:
        raise ColumnsFormatError(f"{len(body)} bytes of values for {len(names)} columns of {rows} rows")
    planes = np.frombuffer(body, dtype=np.uint8).reshape(len(names), 8, rows)
    return {name: planes[i].T.copy().view(dtype).reshape(rows) for i, (name, dtype) in enumerate(names)}
