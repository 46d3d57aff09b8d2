"""RC_CHANNELS_OVERRIDE on the wire: the channels' PWM read from, and patched into, a pilot's frame.

``chan1_raw``..``chan8_raw`` sit before ``target_system``/``target_component``, ``chan9_raw``..
``chan18_raw`` are MAVLink 2 extensions after them (a truncated payload reads them as 0). The
MAVLink spec and ArduPilot (``GCS_MAVLINK::handle_rc_channels_override``) give two values a
meaning: on channels 1-8 ``UINT16_MAX`` is "ignore this field" and 0 "release the override";
on 9-18 0 and ``UINT16_MAX`` are "ignore" and ``UINT16_MAX - 1`` is "release" (``channel_value``).
Patching (``channels_payload``) keeps every other field and byte of the frame as sent.
"""

from __future__ import annotations

import struct

from .dialect import msgid_of, spec
from .errors import WrongMessageError
from .framing import Frame

__all__ = ["RC_CHANNELS_OVERRIDE", "IGNORE", "RELEASE", "channel_value", "channels_payload", "read_channels"]

RC_CHANNELS_OVERRIDE = msgid_of("RC_CHANNELS_OVERRIDE")
_SPEC = spec(RC_CHANNELS_OVERRIDE)
_OFFSETS = tuple(_SPEC.fields[f"chan{n}_raw"].offset for n in range(1, 19))
IGNORE, RELEASE = "ignore", "release"


def _check(frame: Frame) -> None:
    if frame.msgid != RC_CHANNELS_OVERRIDE:
        raise WrongMessageError(f"message id {frame.msgid} is not RC_CHANNELS_OVERRIDE ({RC_CHANNELS_OVERRIDE})")


def read_channels(frame: Frame) -> tuple[int, ...]:
    """The 18 channel fields of a frame as sent (1-based channel n is index n - 1)."""
    _check(frame)
    payload = frame.payload.ljust(_SPEC.length, b"\0")
    return tuple(struct.unpack_from("<H", payload, offset)[0] for offset in _OFFSETS)


def channel_value(raw: int, number: int) -> int | str:
    """What a channel field asks for: a PWM, ``IGNORE`` (keep what the vehicle has) or ``RELEASE``."""
    if raw == 0xFFFF or (number > 8 and raw == 0):
        return IGNORE
    if raw == 0 or (number > 8 and raw == 0xFFFE):
        return RELEASE
    return raw


def channels_payload(frame: Frame, pwm: dict[int, int]) -> bytes:
    """The payload of ``frame`` with channel ``n`` set to ``pwm[n]`` (1-based), every other byte kept."""
    _check(frame)
    payload = bytearray(frame.payload.ljust(_SPEC.length, b"\0"))
    for number, value in pwm.items():
        struct.pack_into("<H", payload, _OFFSETS[number - 1], max(1, min(0xFFFD, int(value))))
    return bytes(payload)
