"""A frame with its payload replaced: what every command the core edits goes out as.

Header bytes (sequence, source ids) and the signature's link id and timestamp are kept; the
length, the CRC (the message's own CRC_EXTRA) and, with ``key``, the signature are redone.
"""

from __future__ import annotations

from .dialect import CRC_EXTRA
from .errors import SigningKeyError
from .framing import Frame, with_crc
from .signing import resign

__all__ = ["with_payload"]


def with_payload(frame: Frame, payload: bytes, key: bytes | None = None) -> bytes:
    """The bytes of ``frame`` with ``payload`` in place of its own (a signed frame needs ``key``)."""
    if frame.signed and key is None:
        raise SigningKeyError(f"this frame (message {frame.msgid}) is signed; re-encoding it needs the signing key")
    hl, raw = frame.header_len, frame.raw
    out = bytearray(raw[:hl]) + payload + bytes(2) + raw[hl + frame.payload_len + 2 :]
    out[1] = len(payload)
    with_crc(out, hl, len(payload), CRC_EXTRA[frame.msgid])
    if frame.signed:
        resign(out, key)
    return bytes(out)
