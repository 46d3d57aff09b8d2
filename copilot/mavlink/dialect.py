"""What the proxy needs to know about each message, read once from pymavlink's dialect.

The frame layer never decodes whole messages; it needs per message id only the CRC_EXTRA
byte, and a few readers need the byte offsets of named fields (the routing targets, the
attitude command, the telemetry that feeds the state estimate). Those come from pymavlink's
``all`` dialect (the union of every bundled dialect, so as few messages as possible are
unknown), computed from each message class's wire-order struct format.

Offsets hold for MAVLink 2 payloads whose trailing zero bytes were truncated on the wire:
``read_fields`` pads the payload back to full length before unpacking.
"""

from __future__ import annotations

import functools
import re
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import all as _dialect

from .errors import UnknownMessageError
from .extra_messages import EXTRA_MESSAGES

__all__ = ["MessageSpec", "FieldSpec", "spec", "CRC_EXTRA", "TARGET_OFFSETS", "read_fields", "field_reader", "msgid_of"]

_TOKEN = re.compile(r"(\d*)([a-zA-Z?])")


@dataclass(frozen=True)
class FieldSpec:
    offset: int  # bytes from the start of the payload
    fmt: str  # struct code with count, e.g. "f", "4f", "16s"


@dataclass(frozen=True)
class MessageSpec:
    msgid: int
    name: str
    crc_extra: int
    length: int  # bytes of the payload without extensions this dialect knows
    fields: dict[str, FieldSpec]  # in wire order


def _build(cls) -> MessageSpec:
    fields, offset = {}, 0
    for name, (count, code) in zip(cls.ordered_fieldnames, _TOKEN.findall(cls.unpacker.format[1:])):
        fmt = f"{count}{code}"
        fields[name] = FieldSpec(offset, fmt)
        offset += struct.calcsize("<" + fmt)
    return MessageSpec(cls.id, cls.msgname, cls.crc_extra, offset, fields)


# The extra messages (PROTOCOL_VERSION) are checksum-verified like the dialect's own.
_SPECS: dict[int, MessageSpec] = {msgid: _build(cls) for msgid, cls in (EXTRA_MESSAGES | _dialect.mavlink_map).items()}
_BY_NAME: dict[str, int] = {s.name: msgid for msgid, s in _SPECS.items()}

#: msgid -> CRC_EXTRA byte; a message id not in here cannot be checksum-verified.
CRC_EXTRA: dict[int, int] = {msgid: s.crc_extra for msgid, s in _SPECS.items()}

#: msgid -> (target_system offset, target_component offset or None), for messages with a target.
TARGET_OFFSETS: dict[int, tuple[int, int | None]] = {
    msgid: (s.fields["target_system"].offset, s.fields["target_component"].offset if "target_component" in s.fields else None)
    for msgid, s in _SPECS.items()
    if "target_system" in s.fields
}


def spec(msgid: int) -> MessageSpec:
    """The dialect's definition of ``msgid``; raises ``UnknownMessageError``."""
    try:
        return _SPECS[msgid]
    except KeyError:
        raise UnknownMessageError(f"message id {msgid} is not in pymavlink's 'all' dialect") from None


def msgid_of(name: str) -> int:
    """Message id of a message name such as ``"SET_ATTITUDE_TARGET"``."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise UnknownMessageError(f"no message named {name!r}") from None


@functools.cache
def field_reader(msgid: int, names: tuple[str, ...]):
    """A fast reader of the named fields (in wire order) of a payload; arrays come back flat.

    One precompiled struct with pad bytes between the fields; a truncated MAVLink 2 payload
    is zero-padded back to full length first.
    """
    s = spec(msgid)
    fmt, pos = "<", 0
    for name in names:
        f = s.fields[name]
        if f.offset < pos:
            raise ValueError(f"fields of {s.name} must be named in wire order; {name!r} comes earlier")
        fmt += f"{f.offset - pos}x{f.fmt}"
        pos = f.offset + struct.calcsize("<" + f.fmt)
    packer, full = struct.Struct(fmt), s.length

    def read(payload: bytes) -> tuple:
        if len(payload) < full:
            payload = payload.ljust(full, b"\0")
        return packer.unpack_from(payload)

    return read


def read_fields(msgid: int, payload: bytes, names: tuple[str, ...]) -> tuple:
    """Unpack the named fields (in wire order) of a payload (zero-padded if truncated)."""
    return field_reader(msgid, tuple(names))(payload)
