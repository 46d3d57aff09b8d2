"""MAVLink 2 message signing, only as far as re-signing a frame the proxy edited.

The signature is ``link_id (1) + timestamp (6, LE, 10 us units) + SHA-256(secret + frame up
to and including the timestamp)[:6]``. An edited frame keeps the original's link id and
timestamp: it replaces that frame, so the receiver's replay check sees the same sequence.
"""

from __future__ import annotations

import hashlib

from .errors import SigningKeyError
from .framing import SIGNATURE_LEN

__all__ = ["check_key", "resign", "signature_ok"]


def check_key(key: bytes) -> bytes:
    key = bytes(key)
    if len(key) != 32:
        raise SigningKeyError(f"a MAVLink 2 signing secret is 32 bytes, got {len(key)}")
    return key


def _digest(raw: bytes | bytearray, key: bytes) -> bytes:
    return hashlib.sha256(key + bytes(raw[:-6])).digest()[:6]


def resign(raw: bytearray, key: bytes) -> bytearray:
    """Recompute the signature of a signed frame (in place) after its CRC was updated."""
    raw[-6:] = _digest(raw, key)
    return raw


def signature_ok(raw: bytes, key: bytes) -> bool:
    """Whether a signed frame's signature verifies under ``key``."""
    return len(raw) > SIGNATURE_LEN and bytes(raw[-6:]) == _digest(raw, key)
