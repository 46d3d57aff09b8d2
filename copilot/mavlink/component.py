"""The co-pilot as a MAVLink component of its own: the frames the proxy adds carry its identity.

The proxy forwards the vehicle's and the pilots' frames as their bytes. What it adds (its
HEARTBEAT, its STATUSTEXT announcements, the commands its 50 Hz timer inserts) must not be
numbered into their streams: every later frame of that stream would then be renumbered and
re-checksummed, and a signed one could not be. So added frames come from a component of their
own: the vehicle's system id and ``MAV_COMP_ID_ONBOARD_COMPUTER`` (191), the id a companion
computer flying a PX4 offboard uses. Its HEARTBEAT says ``MAV_TYPE_ONBOARD_CONTROLLER`` and
``MAV_AUTOPILOT_INVALID``: no ground station takes it for a vehicle, QGroundControl shows its
STATUSTEXT as the vehicle's (tagged with the component id), and neither QGroundControl nor
pymavlink counts its frames as lost ones of the autopilot (both count per source component).

One ``Component`` per side (the pilot links, the vehicle link) keeps that side's sequence, as a
MAVLink library keeps one per channel, so no side sees gaps for frames only the other got. With
a key, each frame is signed as the component's own stream (link id ``COPILOT_LINK_ID``, rising
timestamps), never with a timestamp of a frame someone else sent.

A part of the co-pilot that builds whole messages (the mission upload) hands the core a
``payload(message)`` of each, and the core frames it here once, in the side's sequence.
"""

from __future__ import annotations

import struct

from .dialect import CRC_EXTRA, msgid_of
from .framing import IFLAG_SIGNED, MAGIC_V2, SIGNATURE_LEN, with_crc
from .signing import Signer

__all__ = ["MAV_COMP_ID_ONBOARD_COMPUTER", "Component", "HEARTBEAT", "STATUSTEXT", "payload"]

MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAVLINK_VERSION = 3  # what every MAVLink 2 HEARTBEAT carries in mavlink_version
HEARTBEAT = msgid_of("HEARTBEAT")
STATUSTEXT = msgid_of("STATUSTEXT")
_HEARTBEAT_PAYLOAD = struct.pack("<IBBBBB", 0, MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0,
                                 MAV_STATE_ACTIVE, MAVLINK_VERSION)
_HEADER = 10


def payload(message) -> bytes:
    """The MAVLink 2 payload of a pymavlink message of numeric fields, its trailing zero bytes cut
    (as pymavlink's own ``pack`` sends it: at least one byte)."""
    raw = message.unpacker.pack(*(getattr(message, name) for name in message.ordered_fieldnames))
    return raw.rstrip(b"\0") or raw[:1]


class Component:
    """Frames from (``sysid``, ``compid``) on one side, numbered in their own sequence."""

    def __init__(self, sysid: int, compid: int = MAV_COMP_ID_ONBOARD_COMPUTER, key: bytes | None = None):
        self.sysid, self.compid = sysid, compid
        self.seq = 0  # the next frame's sequence number
        self._signer = None if key is None else Signer(key)

    def frame(self, msgid: int, payload: bytes, unix_time: float) -> bytes:
        """A MAVLink 2 frame of ``payload``: the next sequence number, its checksum, signed with a key."""
        signed = self._signer is not None
        header = bytes([MAGIC_V2, len(payload), IFLAG_SIGNED if signed else 0, 0, self.seq, self.sysid, self.compid,
                        msgid & 0xFF, msgid >> 8 & 0xFF, msgid >> 16])
        self.seq = (self.seq + 1) & 0xFF
        raw = bytes(with_crc(bytearray(header + payload + bytes(2)), _HEADER, len(payload), CRC_EXTRA[msgid]))
        return self._signer.sign(raw + bytes(SIGNATURE_LEN), unix_time) if signed else raw

    def heartbeat(self, unix_time: float) -> bytes:
        return self.frame(HEARTBEAT, _HEARTBEAT_PAYLOAD, unix_time)

    def statustext(self, text: str, severity: int, unix_time: float) -> bytes:
        """A STATUSTEXT of ``text``, cut to the 50 bytes one frame holds."""
        payload = bytes([severity]) + text.encode("ascii", "replace")[:50].ljust(50, b"\0")
        return self.frame(STATUSTEXT, payload, unix_time)
