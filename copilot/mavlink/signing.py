"""MAVLink 2 message signing: checking pilots' frames, re-signing what the proxy changes, key files.

The signature is ``link_id (1) + timestamp (6, LE, 10 us since 2015-01-01 UTC) +
SHA-256(secret + frame up to and including the timestamp)[:6]``. An edited frame keeps the
original's link id and timestamp: it replaces that frame, so the receiver's replay check sees
the same sequence. A frame the proxy adds (``Signer``) has no original: it is a stream of its
own, link id ``COPILOT_LINK_ID``, with timestamps of its own.

``SignatureCheck`` is the receiving side of the spec (mavlink.io, "Message Signing", timestamp
handling), per stream ``(link id, system, component)``:

- the signature must verify under the key ("bad_signature"; a wrong key fails the same way);
- a known stream's timestamp must be greater than its last accepted one ("replay");
- a new stream's first timestamp may be at most one minute behind the local timestamp
  ("stale_stream"), the local timestamp being the larger of the wall clock and every accepted
  timestamp;
- with ``require``, an unsigned frame (MAVLink 1 included) is refused ("unsigned").

The signature is checked before the timestamp and a refused frame changes no state, so only a
key holder moves a stream on (pymavlink records a stream's timestamp before checking the
signature: one forged frame with a far-future timestamp would silence that stream).

``table()`` and ``restore()`` carry the stream table across a restart (``copilot.signing_state``
keeps it in a file), so a frame captured before the restart is still a replay after it.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from .errors import SigningKeyError
from .framing import SIGNATURE_LEN, Frame

__all__ = [
    "COPILOT_LINK_ID",
    "SignatureCheck",
    "Signer",
    "check_key",
    "load_key",
    "mavlink_timestamp",
    "resign",
    "signature_ok",
]

MAVLINK_EPOCH = 1420070400  # s, 2015-01-01 UTC as a Unix time
NEW_STREAM_WINDOW = 60 * 100_000  # 10 us units: one minute, as the spec and pymavlink allow
COPILOT_LINK_ID = 255  # the stream of frames the proxy adds; pilots' links count up from 0 or 1


def check_key(key: bytes) -> bytes:
    key = bytes(key)
    if len(key) != 32:
        raise SigningKeyError(f"a MAVLink 2 signing secret is 32 bytes, got {len(key)}")
    return key


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret in a key file: 64 hex digits (surrounding whitespace ignored) or 32 raw bytes.

    Like ssh with a private key, a file that its group or others may access is refused.
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode & 0o777
        data = path.read_bytes()
    except OSError as error:
        raise SigningKeyError(f"cannot read signing key file {str(path)!r}: {error.strerror}") from None
    if mode & 0o077:
        raise SigningKeyError(f"permissions {mode:04o} for signing key file {str(path)!r} are too open: it must "
                              f"be readable by its owner only (chmod 600 {path})")
    text = data.strip()
    if len(text) == 64 and all(c in b"0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text.decode())
    if len(data) == 32 and not all(c in b"0123456789abcdefABCDEF" for c in data):  # 32 hex digits: half a key
        return data
    raise SigningKeyError(
        f"signing key file {str(path)!r} holds neither 64 hex digits nor 32 raw bytes. Make one with "
        f"`(umask 077; openssl rand -hex 32 > {path})`, or from a MAVProxy `signing setup` passphrase (its key "
        f"is the passphrase's SHA-256) with `(umask 077; printf %s PASSPHRASE | sha256sum | cut -c1-64 > {path})`")


def mavlink_timestamp(unix_time: float) -> int:
    """A Unix time in the signature's unit: 10 us since 2015-01-01 UTC."""
    return int((unix_time - MAVLINK_EPOCH) * 100_000)


def _digest(raw: bytes | bytearray, key: bytes) -> bytes:
    return hashlib.sha256(key + bytes(raw[:-6])).digest()[:6]


def resign(raw: bytearray, key: bytes) -> bytearray:
    """Recompute the signature of a signed frame (in place) after its CRC was updated."""
    raw[-6:] = _digest(raw, key)
    return raw


def signature_ok(raw: bytes, key: bytes) -> bool:
    """Whether a signed frame's signature verifies under ``key``."""
    return len(raw) > SIGNATURE_LEN and bytes(raw[-6:]) == _digest(raw, key)


class SignatureCheck:
    """Accepts or refuses each frame from the pilot side; ``check`` says why not (``None``: accepted)."""

    def __init__(self, key: bytes, require: bool = False):
        self.key = check_key(key)
        self.require = require
        self.timestamp = 0  # the local timestamp: max(wall clock, every accepted timestamp)
        self._streams: dict[tuple[int, int, int], int] = {}  # (link id, system, component) -> last timestamp
        self.changed = False  # a stream moved on since ``table()`` was last taken

    def check(self, frame: Frame, unix_time: float) -> str | None:
        if not frame.signed:
            return "unsigned" if self.require else None
        raw = frame.raw
        if not signature_ok(raw, self.key):
            return "bad_signature"
        stamp = int.from_bytes(raw[-12:-6], "little")
        stream = (raw[-13], frame.sysid, frame.compid)
        local = max(self.timestamp, mavlink_timestamp(unix_time))
        last = self._streams.get(stream)
        if last is None:
            if stamp + NEW_STREAM_WINDOW < local:
                return "stale_stream"
        elif stamp <= last:
            return "replay"
        self._streams[stream] = stamp
        self.timestamp = max(local, stamp)
        self.changed = True
        return None

    def table(self) -> dict:
        """The local timestamp and every stream's last one, as plain data (``restore`` takes it back)."""
        self.changed = False
        return {"timestamp": self.timestamp,
                "streams": [[*stream, stamp] for stream, stamp in sorted(self._streams.items())]}

    def restore(self, timestamp: int, streams: list[tuple[int, int, int, int]]) -> None:
        """Take back a saved table: each stream's last timestamp, and the local one."""
        for link_id, system, component, stamp in streams:
            key = (link_id, system, component)
            self._streams[key] = max(stamp, self._streams.get(key, 0))
        self.timestamp = max(self.timestamp, timestamp)


class Signer:
    """Signs the frames the proxy adds as its own stream: link id ``COPILOT_LINK_ID``, rising timestamps."""

    def __init__(self, key: bytes, link_id: int = COPILOT_LINK_ID):
        self.key = check_key(key)
        self.link_id = link_id
        self.timestamp = 0  # the last one used

    def sign(self, raw: bytes, unix_time: float) -> bytes:
        """A signed frame's bytes with this stream's link id, the next timestamp and a new signature."""
        self.timestamp = max(self.timestamp + 1, mavlink_timestamp(unix_time))
        out = bytearray(raw)
        out[-13] = self.link_id
        out[-12:-6] = self.timestamp.to_bytes(6, "little")
        return bytes(resign(out, self.key))
