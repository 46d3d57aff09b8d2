"""Telemetry logs in the format MAVProxy and QGroundControl write (``.tlog``).

Each record is an 8-byte big-endian Unix timestamp in microseconds followed by one raw
frame, exactly as it crossed the wire; both directions go into one file. pymavlink reads
it back with ``mavutil.mavlink_connection("x.tlog")`` (and ``mavlogdump.py``).

Writes are buffered, but a write whose time is ``flush_every`` (0.5 s) past the last flush
hands the buffer to the OS, so a process killed mid-flight (``kill -9``) leaves a file that
lacks at most the last half second of frames; the OS still writes what it was given (a
power cut can lose more: there is no fsync). A record cut in half at the end is a torn tail
that ``read_tlog`` and ``mavlogdump.py`` stop at.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

from .errors import FrameError
from .framing import Frame, frame_length, parse_frame

__all__ = ["TlogWriter", "read_tlog"]

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends frames to a .tlog; buffered (at most ``flush_every`` s of frames), so ``close`` it (or use ``with``)."""

    def __init__(self, path: str | Path, flush_every: float = 0.5):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "ab", buffering=1 << 16)
        self.flush_every = flush_every  # s of frame time
        self._next_flush = -float("inf")

    def write(self, raw: bytes, unix_time: float) -> None:
        self._file.write(_STAMP.pack(int(unix_time * 1e6)) + raw)
        if unix_time >= self._next_flush:
            self._file.flush()
            self._next_flush = unix_time + self.flush_every

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_tlog(path: str | Path) -> Iterator[tuple[float, Frame]]:
    """(Unix time, frame) of every record, in order; stops at the first record that is not a valid frame (a torn tail)."""
    data = Path(path).read_bytes()
    i = 0
    while i + _STAMP.size < len(data):
        (stamp,) = _STAMP.unpack_from(data, i)
        i += _STAMP.size
        n = frame_length(data, i)
        if n is None or i + n > len(data):
            return
        try:
            frame = parse_frame(data[i : i + n])
        except FrameError:
            return
        yield stamp / 1e6, frame
        i += n
