"""Every CRC of an MCAP file checked: chunks, attachments, the data section and the summary.

A stand-in until the logs layer's own verifier is merged (the run store calls :func:`check`
before it reuses a log). A file that fails raises :class:`InputError` naming it and what is
damaged; a truncated file says so, and that ``mcap recover`` can salvage its complete chunks.
"""

from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import AttachmentIndex, Chunk
from mcap.stream_reader import CRCValidationError, StreamReader, get_chunk_data_stream

from rafnn_cli.errors import InputError

_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, crc


def check(path: Path) -> None:
    """Raise :class:`InputError` unless every CRC of the MCAP file ``path`` matches."""
    try:
        data = path.read_bytes()
    except OSError as error:
        raise InputError(str(path), f"cannot open: {error.strerror or error}") from None
    if not data.startswith(_MAGIC):
        raise InputError(str(path), "not an MCAP file")
    footer_at = len(data) - len(_MAGIC) - _FOOTER_BYTES
    if footer_at < len(_MAGIC) or not data.endswith(_MAGIC) or data[footer_at] != Opcode.FOOTER:
        raise InputError(str(path), "truncated MCAP file (no footer); `mcap recover` can salvage its complete chunks")
    summary_start, _offsets, summary_crc = struct.unpack_from("<QQI", data, footer_at + 9)
    start = summary_start or footer_at
    if summary_crc != 0 and zlib.crc32(data[start : len(data) - len(_MAGIC) - 4]) != summary_crc:
        raise InputError(str(path), "the summary section fails its CRC")
    chunks = 0
    try:
        for record in StreamReader(io.BytesIO(data), validate_crcs=True, emit_chunks=True).records:
            if isinstance(record, Chunk):
                get_chunk_data_stream(record, validate_crc=True)
                chunks += 1
            elif isinstance(record, AttachmentIndex):
                _check_attachment(path, data, record)
    except CRCValidationError as error:
        part = "a chunk" if isinstance(error.record, Chunk) else "the data section (messages or attachments)"
        raise InputError(str(path), f"{part} fails its CRC (after {chunks} good chunk(s))") from None
    except McapError as error:
        raise InputError(str(path), f"damaged MCAP data after {chunks} good chunk(s): {error}") from None
    except (struct.error, EOFError, ValueError, zlib.error, RuntimeError) as error:
        raise InputError(str(path), f"damaged MCAP data after {chunks} good chunk(s): {error}") from None


def _check_attachment(path: Path, data: bytes, index: AttachmentIndex) -> None:
    """An attachment record's CRC (over its fields before the CRC; zero means not computed)."""
    record = data[index.offset : index.offset + index.length]
    if len(record) != index.length or index.length < 13 or record[0] != Opcode.ATTACHMENT:
        raise InputError(str(path), f"attachment {index.name!r}: the summary's index points at no attachment")
    (crc,) = struct.unpack_from("<I", record, len(record) - 4)
    if crc != 0 and zlib.crc32(record[9:-4]) != crc:
        raise InputError(str(path), f"attachment {index.name!r} fails its CRC")
