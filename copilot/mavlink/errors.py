"""Errors of the MAVLink layer, one tree, each also a builtin so callers can catch broadly.

    MavlinkError                         base of everything raised here
    ├── FrameError (ValueError)          bytes are not one valid MAVLink frame
    │   └── CrcError                     ... because the checksum does not match
    ├── UnknownMessageError (KeyError)   a message id the dialect does not define
    ├── WrongMessageError (ValueError)   a frame of another message than the function handles
    ├── SigningKeyError (ValueError)     a signing secret that is not 32 bytes, or a key file not to use
    ├── SigningStateError (ValueError)   a saved signing stream table that cannot be read back
    └── ConnectionStringError (ValueError)  a link URL that is not udpin:/udpout:/tcpin:/tcp:

These are raised only by the one-shot helpers (``parse_frame``, ``decode_attitude_target``,
``parse_connection_string``...). The streaming paths (``FrameParser``, ``ProxyCore``) never raise
on input: a malformed frame there becomes a counted ``FrameDropped`` event, and an assist that
fails becomes a recorded fallback (errors as data).
"""

from __future__ import annotations

__all__ = [
    "MavlinkError",
    "FrameError",
    "CrcError",
    "UnknownMessageError",
    "WrongMessageError",
    "SigningKeyError",
    "SigningStateError",
    "ConnectionStringError",
]


class MavlinkError(Exception):
    """Base of every error the MAVLink layer raises."""


class FrameError(MavlinkError, ValueError):
    """The bytes are not one complete, valid MAVLink v1/v2 frame."""


class CrcError(FrameError):
    """The frame's checksum does not match its header, payload and CRC_EXTRA."""


class UnknownMessageError(MavlinkError, KeyError):
    """The dialect has no definition for this message id."""


class WrongMessageError(MavlinkError, ValueError):
    """A frame of another message id than the function handles."""


class SigningKeyError(MavlinkError, ValueError):
    """A MAVLink 2 signing secret must be exactly 32 bytes, from a file only its owner may read."""


class SigningStateError(MavlinkError, ValueError):
    """A saved signing stream table that cannot be read, or that this version did not write."""


class ConnectionStringError(MavlinkError, ValueError):
    """A connection string the links layer cannot open."""
