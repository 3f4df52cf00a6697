"""The framing of an ``.rrd`` stream, read without Rerun: to drop its footer, to tell a whole file from a cut one.

A stream (Rerun 0.41, ``RRF2``) is a 12-byte header, then messages, each a little-endian u64
kind and u64 length followed by that many bytes. An ``End`` message (kind 0) starts the footer
(the chunk manifest, for random access) and a 32-byte trailer closes it. A stream without a
footer simply ends after its last message, which is how ``FileSink(write_footer=False)`` writes
it and how the viewer, ``RrdReader`` and the catalog server read it.

Why this exists: Rerun's own file sink logs a failed write (a full disk) and goes on, so a
cut-off recording looked finished. Recordings are now encoded in memory and written by Python
(``recording.build_recording``), which raises on a failed write, and a file left damaged by
anything else is found by :func:`is_whole` before a study reuses it.
"""

from __future__ import annotations

import struct
from pathlib import Path

MAGIC = b"RRF2"
_HEADER = 12  # magic, version, options
_MESSAGE = struct.Struct("<QQ")  # kind, length
_END = 0
_TRAILER = 32


def _messages_end(read_at, size: int) -> int | None:  # noqa: ANN001 - a reader of (offset, n) -> bytes
    """The offset where the stream's messages end (its size, or where its End message begins),
    or None if the framing does not hold: a message runs past the end, or bytes trail it."""
    off = _HEADER
    while off < size:
        if off + _MESSAGE.size > size:
            return None
        kind, length = _MESSAGE.unpack(read_at(off, _MESSAGE.size))
        if kind == _END:
            return off if off + _MESSAGE.size + length + _TRAILER == size else None
        off += _MESSAGE.size + length
        if off > size:
            return None
    return off


def without_footer(data: bytes) -> bytes:
    """``data`` up to its End message: the stream ``FileSink(write_footer=False)`` writes (the
    footer is about 110 KB, a third of a recording). A stream whose framing is not the one this
    module knows (another Rerun version) is returned whole: a larger file, never a broken one."""
    if data[:4] != MAGIC:
        return data
    end = _messages_end(lambda off, n: data[off:off + n], len(data))
    return data[:end] if end is not None else data


def is_whole(path: Path) -> bool:
    """Whether ``path`` is a complete ``.rrd`` stream: its header, then messages that end where the
    file does (or a footer that does). Reads the 16-byte header of each message, not its body:
    about 60 reads for a recording of the paper study."""
    try:
        with path.open("rb") as f:
            size = f.seek(0, 2)
            f.seek(0)
            if size < _HEADER or f.read(4) != MAGIC:
                return False

            def read_at(off: int, n: int) -> bytes:
                f.seek(off)
                return f.read(n)

            return _messages_end(read_at, size) is not None
    except OSError:
        return False
