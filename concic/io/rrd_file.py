"""Open a ``.rrd`` for reading, also when its writer died mid-file (SIGKILL, full disk).

An ``.rrd`` is a 12-byte file header (``RRF2``, version, options) followed by
messages, each a 16-byte header (kind and payload length, little-endian u64)
and its payload; a cleanly closed file ends with an end message and a footer.
rerun's reader refuses a file whose last message is cut short ("payload
exceeds file size") although every message before it is whole. So the
messages' headers are walked first (a seek per message, no payload read):
when the file ends inside a message, the reader is given a copy of the
prefix of whole messages, which rerun reads as a file without a footer.
"""

from __future__ import annotations

import contextlib
import os
import struct
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

FILE_HEADER_BYTES = 12
MESSAGE_HEADER_BYTES = 16
MAGIC = b"RRF2"
END_KIND = 0


@dataclass(frozen=True)
class RrdExtent:
    """How much of an ``.rrd`` is whole messages."""

    size_bytes: int
    whole_bytes: int  # the file header and every complete message
    complete: bool  # ended by rerun's end message (the writer closed the file)

    @property
    def truncated(self) -> bool:
        return not self.complete and self.whole_bytes < self.size_bytes


def rrd_extent(path: str | Path) -> RrdExtent:
    """Walk the message headers of ``path`` and report where its whole messages end."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if f.read(4) != MAGIC or size < FILE_HEADER_BYTES:
            # not rerun's framing (or an empty file): let rerun's reader say what it is
            return RrdExtent(size, size, True)
        pos = FILE_HEADER_BYTES
        while pos + MESSAGE_HEADER_BYTES <= size:
            f.seek(pos)
            kind, length = struct.unpack("<QQ", f.read(MESSAGE_HEADER_BYTES))
            end = pos + MESSAGE_HEADER_BYTES + length
            if end > size:
                break
            pos = end
            if kind == END_KIND:
                return RrdExtent(size, pos, True)
        return RrdExtent(size, pos, False)


@contextlib.contextmanager
def readable_rrd(path: str | Path) -> Iterator[Path]:
    """A path rerun's reader can open holding every whole message of ``path``: the file
    itself, or a temporary copy of its whole-message prefix when it is cut short."""
    path = Path(path)
    extent = rrd_extent(path)
    if not extent.truncated:
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="concic-rrd-") as tmp:
        copy = Path(tmp) / path.name
        with open(path, "rb") as src, open(copy, "wb") as dst:
            remaining = extent.whole_bytes
            while remaining > 0:
                block = src.read(min(remaining, 1 << 20))
                if not block:
                    break
                dst.write(block)
                remaining -= len(block)
        yield copy


def open_reader(path: Path):
    """rerun's ``RrdReader`` on ``path``, quiet about a missing footer (a truncated or
    still-growing recording has none; the reader falls back to a whole-file scan)."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        return RrdReader(str(path))
