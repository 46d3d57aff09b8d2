"""MANUAL_CONTROL on the wire: the four stick axes read from, and patched into, a pilot's frame.

A ground station's joystick (QGroundControl, MAVProxy's joystick module) sends
``MANUAL_CONTROL`` with x = pitch, y = roll, z = throttle, r = yaw as int16 in -1000..1000
(PX4 reads z in 0..1000, for backwards compatibility), ``INT16_MAX`` meaning "this axis is
invalid", plus buttons and the MAVLink 2 extensions (``buttons2``, ``enabled_extensions``,
the pitch/roll extension axes and six aux axes). ``target`` is a system id only.

Encoding *patches* the four axes into the original payload and recomputes the CRC
(CRC_EXTRA 243), so the buttons, the target and every extension field survive as sent, like
``copilot.mavlink.attitude`` does for SET_ATTITUDE_TARGET. What the axes mean (tilt, yaw
rate, thrust or climb rate) depends on the vehicle's parameters and mode: that is
``copilot.mavlink.sticks``.
"""

from __future__ import annotations

import struct

from .dialect import msgid_of, spec
from .errors import WrongMessageError
from .framing import Frame
from .payload import with_payload

__all__ = ["MANUAL_CONTROL", "INVALID", "AXIS_RANGES", "read_axes", "manual_target", "axes_payload", "with_axes"]

MANUAL_CONTROL = msgid_of("MANUAL_CONTROL")
_SPEC = spec(MANUAL_CONTROL)
_AXES = struct.Struct("<4h")  # x, y, z, r at the payload's start
_TARGET = _SPEC.fields["target"].offset
_BASE_LEN = _SPEC.fields["buttons2"].offset  # the MAVLink 1 payload: axes, buttons, target

INVALID = 32767  # INT16_MAX: the sender has no such axis
AXIS_RANGES = ((-1000, 1000), (-1000, 1000), (0, 1000), (-1000, 1000))
"""(low, high) of x (pitch), y (roll), z (throttle, PX4's 0..1000) and r (yaw)."""


def _check(frame: Frame) -> None:
    if frame.msgid != MANUAL_CONTROL:
        raise WrongMessageError(f"message id {frame.msgid} is not MANUAL_CONTROL ({MANUAL_CONTROL})")


def read_axes(frame: Frame) -> tuple[int, int, int, int]:
    """(x, y, z, r) of a MANUAL_CONTROL frame, as sent (``INVALID`` included)."""
    _check(frame)
    return _AXES.unpack_from(frame.payload.ljust(_AXES.size, b"\0"))


def manual_target(payload: bytes) -> int:
    """The target system of a MANUAL_CONTROL payload (0 where MAVLink 2 truncated it away)."""
    return payload[_TARGET] if len(payload) > _TARGET else 0


def axes_payload(frame: Frame, axes) -> bytes:
    """The payload of ``frame`` with its four axes replaced by ``axes`` (ints, clamped to int16)."""
    _check(frame)
    payload = bytearray(frame.payload.ljust(_BASE_LEN, b"\0"))
    _AXES.pack_into(payload, 0, *(max(-32768, min(32767, int(v))) for v in axes))
    return bytes(payload)


def with_axes(frame: Frame, axes, key: bytes | None = None) -> bytes:
    """The bytes of ``frame`` with its four axes replaced (``axes_payload``).

    A signed frame needs ``key``: the CRC is recomputed and the signature redone.
    """
    return with_payload(frame, axes_payload(frame, axes), key)
