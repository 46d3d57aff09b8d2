"""MAVLink v1/v2 frames from a byte stream, by the header alone (no message decode).

    v1: FE len seq sys comp msgid                      payload crc(2)
    v2: FD len iflags cflags seq sys comp msgid(3 LE)  payload crc(2) [signature(13)]

``FrameParser.feed`` takes whatever bytes arrived and returns the complete frames plus a
``FrameDropped`` event for everything it had to skip; it never raises. A candidate frame is
accepted when its checksum (X.25 over header and payload, then the message's CRC_EXTRA)
matches; after a bad one the parser resynchronises one byte further on. A candidate cut off
by the end of a datagram, or one in a stream that a checked frame starts inside of, is noise.
So is a signed frame that a checked frame starts inside the signature of: the checksum does
not cover the signature, so a signed frame cut short there would otherwise pass and swallow
the start of the valid frame behind it. In a stream that next frame may not have arrived in
full yet: the signed frame goes out, and the bytes from the magic byte in its signature are
kept until the rest tells whether a frame started there.

A message id the dialect does not know cannot be checked. Like mavlink-router the parser
still forwards it, but only while in sync (nothing skipped since the last good frame or the
start of the datagram) and only when what follows is the end of the data or a chain of
frames ending in a checked one, so a stray magic byte in line noise cannot swallow the
valid frames behind it. After noise, only a checked frame resynchronises.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from fastcrc.crc16 import mcrf4xx  # CRC-16/MCRF4XX is MAVLink's X.25 checksum; pymavlink requires fastcrc

from .dialect import CRC_EXTRA
from .errors import CrcError, FrameError

__all__ = [
    "MAGIC_V1",
    "MAGIC_V2",
    "IFLAG_SIGNED",
    "SIGNATURE_LEN",
    "Frame",
    "FrameDropped",
    "FrameParser",
    "parse_frame",
    "frame_length",
    "frame_crc",
    "with_crc",
]

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_V1 = 6  # bytes before the payload, magic included
HEADER_V2 = 10
IFLAG_SIGNED = 0x01  # the only incompatibility flag MAVLink 2 defines
SIGNATURE_LEN = 13  # link id (1) + timestamp (6) + truncated SHA-256 (6)
_MAX_PENDING = 2 * (HEADER_V2 + 255 + 2 + SIGNATURE_LEN)  # stream bytes kept while waiting
_EXTRA = {msgid: bytes((extra,)) for msgid, extra in CRC_EXTRA.items()}  # ready to feed the CRC
_MAGIC = re.compile(b"[\xfd\xfe]")


class Frame:
    """One complete frame: its exact bytes plus the header fields routing needs."""

    __slots__ = ("raw", "version", "msgid", "sysid", "compid", "seq", "header_len", "payload_len", "signed", "checked")

    def __init__(self, raw, version, msgid, sysid, compid, seq, header_len, payload_len, signed, checked):
        self.raw: bytes = raw
        self.version: int = version  # 1 or 2
        self.msgid: int = msgid
        self.sysid: int = sysid
        self.compid: int = compid
        self.seq: int = seq
        self.header_len: int = header_len
        self.payload_len: int = payload_len
        self.signed: bool = signed
        self.checked: bool = checked  # False: unknown message id, CRC not verifiable

    @property
    def payload(self) -> bytes:
        return self.raw[self.header_len : self.header_len + self.payload_len]

    def __repr__(self) -> str:
        return (
            f"Frame(v{self.version} msgid={self.msgid} {self.sysid}/{self.compid} seq={self.seq} "
            f"len={len(self.raw)}{' signed' if self.signed else ''})"
        )


@dataclass(frozen=True, slots=True)
class FrameDropped:
    """Bytes the parser skipped.

    ``reason``: "garbage" (bytes between frames, or a frame cut off by the end of a datagram),
    "bad_crc" / "bad_flags" (a candidate header that failed; its bytes count as garbage), or
    "truncated" (a stream's unfinished tail longer than any frame).
    """

    reason: str
    nbytes: int


def frame_crc(raw: bytes | bytearray, header_len: int, payload_len: int, crc_extra: int) -> int:
    """X.25 checksum of a frame: header (without magic) and payload, then CRC_EXTRA."""
    end = header_len + payload_len
    return mcrf4xx(bytes((crc_extra,)), mcrf4xx(bytes(raw[1:end]), 0xFFFF))


def with_crc(raw: bytearray, header_len: int, payload_len: int, crc_extra: int) -> bytearray:
    """Write the checksum of an edited frame into its CRC bytes (in place) and return it."""
    crc = frame_crc(raw, header_len, payload_len, crc_extra)
    end = header_len + payload_len
    raw[end] = crc & 0xFF
    raw[end + 1] = crc >> 8
    return raw


def _candidate(data: bytes, i: int):
    """Header of the frame starting at ``data[i]`` (a magic byte).

    Returns ``(frame_len, header_len, payload_len, msgid, signed)``; ``None`` when more
    bytes are needed to know; ``"bad_flags"`` when it cannot be a frame.
    """
    avail = len(data) - i
    if data[i] == MAGIC_V2:
        if avail < HEADER_V2:
            return None
        iflags = data[i + 2]
        if iflags & ~IFLAG_SIGNED:
            return "bad_flags"
        plen = data[i + 1]
        signed = bool(iflags)
        flen = HEADER_V2 + plen + 2 + (SIGNATURE_LEN if signed else 0)
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        return flen, HEADER_V2, plen, msgid, signed
    if avail < HEADER_V1:
        return None
    plen = data[i + 1]
    return HEADER_V1 + plen + 2, HEADER_V1, plen, data[i + 5], False


def _crc_ok(data: bytes, i: int, header_len: int, payload_len: int, extra: bytes) -> bool:
    end = i + header_len + payload_len
    crc = mcrf4xx(extra, mcrf4xx(data[i + 1 : end], 0xFFFF))
    return data[end] == crc & 0xFF and data[end + 1] == crc >> 8


def _followed_by_frame(data: bytes, j: int, datagram: bool) -> bool | None:
    """Whether ``j`` is the end of the data or starts frames that end in a checked one.

    ``None``: a stream must wait for more bytes to tell.
    """
    while j < len(data):
        if data[j] != MAGIC_V1 and data[j] != MAGIC_V2:
            return False
        head = _candidate(data, j)
        if head == "bad_flags":
            return False
        if head is None or j + head[0] > len(data):
            return False if datagram else None
        flen, hl, plen, msgid, _ = head
        extra = _EXTRA.get(msgid)
        if extra is not None:
            return _crc_ok(data, j, hl, plen, extra)
        j += flen
    return True


def _checked_at(data: bytes, j: int) -> bool:
    """Whether a complete frame of a known message with a good checksum starts at ``data[j]``."""
    if j >= len(data) or (data[j] != MAGIC_V1 and data[j] != MAGIC_V2):
        return False
    head = _candidate(data, j)
    if head is None or head == "bad_flags" or j + head[0] > len(data):
        return False
    extra = _EXTRA.get(head[3])
    return extra is not None and _crc_ok(data, j, head[1], head[2], extra)


def _checked_frame_after(data: bytes, j: int, end: int | None = None) -> bool:
    """Whether a checked frame (``_checked_at``) starts in ``data[j:end]``."""
    end = len(data) if end is None else end
    while (j := _next_magic(data, j, end)) < end:
        if _checked_at(data, j):
            return True
        j += 1
    return False


def _undecided(data: bytes, j: int, end: int) -> int:
    """The first magic byte in ``data[j:end]`` that may start a frame of a known message the data
    does not hold yet (a stream must wait to tell), or -1."""
    while (j := _next_magic(data, j, end)) < end:
        head = _candidate(data, j)
        if head is None or (head != "bad_flags" and j + head[0] > len(data) and head[3] in _EXTRA):
            return j
        j += 1
    return -1


def _resume(data: bytes, overlap: int) -> int | None:
    """Where a stream goes on when its first ``overlap`` bytes ended a signed frame already sent
    but may also start the next frame (its signature was cut short); ``None``: wait for more."""
    if _checked_at(data, overlap):  # the signed frame was whole
        return overlap
    j = 0
    while (j := _next_magic(data, j, overlap)) < overlap:
        if _checked_at(data, j):
            return j
        j += 1
    # Still undecided, unless a checked frame further on shows the would-be frame was noise.
    if len(data) <= _MAX_PENDING and _undecided(data, 0, overlap) >= 0 and not _checked_frame_after(data, overlap):
        return None
    return overlap


class FrameParser:
    """Incremental parser for one byte stream (a TCP connection, or a UDP peer's datagrams).

    With ``datagram=True`` each ``feed`` is a whole datagram: a frame cut off at its end is
    dropped as "truncated" instead of waiting for bytes that will never come.
    """

    def __init__(self, datagram: bool = False):
        self.datagram = datagram
        self._pending = b""
        self._overlap = 0  # leading bytes of _pending that end a frame already returned
        self._synced = True  # nothing skipped since the last good frame
        self.garbage_bytes = 0
        self.errors = 0  # bad-CRC and bad-flag candidates

    def feed(self, data: bytes) -> list[Frame | FrameDropped]:
        if not self._pending and len(data) > HEADER_V2 and data[0] == MAGIC_V2 and data[2] <= IFLAG_SIGNED:
            frame = _single_v2(data)  # the common case, one whole MAVLink 2 frame: no scanning
            if frame is not None:
                self._synced = True
                return [frame]
        i = 0
        if self._pending:
            data = self._pending + data
            self._pending = b""
            if self._overlap:
                i = _resume(data, self._overlap)
                if i is None:
                    self._pending = data
                    return []
                self._overlap = 0
        elif self.datagram:
            self._synced = True
        out: list[Frame | FrameDropped] = []
        n, skipped = len(data), 0
        while i < n:
            b = data[i]
            if b != MAGIC_V2 and b != MAGIC_V1:
                j = _next_magic(data, i)
                skipped += j - i
                i = j
                continue
            head = _candidate(data, i)
            if head is None or (head != "bad_flags" and i + head[0] > n):
                # Incomplete. A datagram has no more to come; in a stream, a checked frame
                # starting inside the claimed span shows this magic byte was noise.
                if self.datagram or _checked_frame_after(data, i + 1):
                    skipped += 1
                    i += 1
                    continue
                break
            if head == "bad_flags":
                out.append(FrameDropped("bad_flags", 0))
                self.errors += 1
                skipped += 1
                i += 1
                continue
            flen, hl, plen, msgid, signed = head
            extra, tail = _EXTRA.get(msgid), None  # tail: a magic byte in the signature
            if extra is None:
                ok = skipped == 0 and self._synced and _followed_by_frame(data, i + flen, self.datagram)
                if ok is None:
                    break
            else:
                ok = _crc_ok(data, i, hl, plen, extra)
                if not ok:
                    out.append(FrameDropped("bad_crc", 0))
                    self.errors += 1
                elif signed and (tail := _MAGIC.search(data, i + hl + plen + 2, i + flen)):
                    # The CRC does not cover the signature: a checked frame starting in it cut it short.
                    ok = not _checked_frame_after(data, tail.start(), i + flen)
            if not ok:
                skipped += 1
                i += 1
                continue
            if skipped:
                out.append(FrameDropped("garbage", skipped))
                self.garbage_bytes += skipped
                skipped = 0
            raw = data if (i == 0 and flen == n) else data[i : i + flen]
            out.append(_frame(raw, data, i, head, extra is not None))
            self._synced = True
            i += flen
            if tail and not self.datagram and (m := _undecided(data, tail.start(), i)) >= 0 and not _checked_at(data, i):
                # A stream's next frame may have begun inside this signature and not be here
                # in full yet: keep those bytes, to tell when the rest comes (``_resume``).
                self._pending, self._overlap = data[m:], i - m
                return out
        if skipped:
            out.append(FrameDropped("garbage", skipped))
            self.garbage_bytes += skipped
            self._synced = False
        if i < n:
            rest = data[i:]
            if self.datagram or len(rest) > _MAX_PENDING:
                out.append(FrameDropped("truncated", len(rest)))
                self.garbage_bytes += len(rest)
            else:
                self._pending = rest
        return out


def _single_v2(data: bytes) -> Frame | None:
    """``data`` as one checked MAVLink 2 frame, or ``None`` if it is anything else."""
    plen = data[1]
    signed = data[2] == IFLAG_SIGNED
    if len(data) != HEADER_V2 + plen + 2 + (SIGNATURE_LEN if signed else 0):
        return None
    msgid = data[7] | data[8] << 8 | data[9] << 16
    extra = _EXTRA.get(msgid)
    if extra is None:
        return None
    end = HEADER_V2 + plen
    crc = mcrf4xx(extra, mcrf4xx(data[1:end], 0xFFFF))
    if data[end] != crc & 0xFF or data[end + 1] != crc >> 8:
        return None
    return Frame(data, 2, msgid, data[5], data[6], data[4], HEADER_V2, plen, signed, True)


def _frame(raw: bytes, data: bytes, i: int, head: tuple, checked: bool) -> Frame:
    flen, hl, plen, msgid, signed = head
    o = i + (2 if hl == HEADER_V2 else 0)  # v2 has the two flag bytes before seq/sys/comp
    return Frame(raw, 2 if hl == HEADER_V2 else 1, msgid, data[o + 3], data[o + 4], data[o + 2], hl, plen, signed, checked)


def _next_magic(data: bytes, i: int, end: int | None = None) -> int:
    """Index of the next magic byte in ``data[i:end]``, or ``end`` (default ``len(data)``)."""
    if end is None:
        end = len(data)
    a = data.find(b"\xfd", i, end)
    b = data.find(b"\xfe", i, end)
    if a < 0:
        return end if b < 0 else b
    return a if b < 0 or a < b else b


def frame_length(data: bytes, i: int = 0) -> int | None:
    """Total length of the frame whose header starts at ``data[i]``; ``None`` if unreadable."""
    head = _candidate(data, i) if i < len(data) and data[i] in (MAGIC_V1, MAGIC_V2) else None
    return None if head is None or head == "bad_flags" else head[0]


def parse_frame(raw: bytes) -> Frame:
    """Exactly one frame from ``raw``; raises ``FrameError`` (``CrcError``) otherwise."""
    raw = bytes(raw)
    if not raw or raw[0] not in (MAGIC_V1, MAGIC_V2):
        raise FrameError("a MAVLink frame starts with 0xFE (v1) or 0xFD (v2)")
    head = _candidate(raw, 0)
    if head is None:
        raise FrameError(f"{len(raw)} bytes are too short for a MAVLink header")
    if head == "bad_flags":
        raise FrameError(f"unknown incompatibility flags 0x{raw[2]:02x}")
    flen, hl, plen, msgid, _ = head
    if flen != len(raw):
        raise FrameError(f"header says {flen} bytes, got {len(raw)}")
    extra = _EXTRA.get(msgid)
    if extra is not None and not _crc_ok(raw, 0, hl, plen, extra):
        raise CrcError(f"checksum mismatch for message id {msgid}")
    return _frame(raw, raw, 0, head, extra is not None)
