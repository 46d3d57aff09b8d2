"""MAVLink messages that pymavlink 2.4.50 leaves out of every dialect, defined as it would generate them.

PROTOCOL_VERSION (id 300) is what QGroundControl asks a PX4 vehicle for on connect to pick
MAVLink 2; none of pymavlink's bundled dialects has it. The class here packs and decodes like a
generated one: the simulated vehicle sends it, the proxy's dialect table (``dialect.py``) takes
its CRC_EXTRA so the frame is checksum-verified, and a pymavlink parser decodes it once the class
is in its dialect module's ``mavlink_map`` (as the tests put it there).
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as _common

__all__ = ["EXTRA_MESSAGES", "MAVLINK_MSG_ID_PROTOCOL_VERSION", "MAVLink_protocol_version_message"]

MAVLINK_MSG_ID_PROTOCOL_VERSION = 300


class MAVLink_protocol_version_message(_common.MAVLink_message):
    """Version and capability of the protocol (common.xml); ``version`` 200 means MAVLink 2.0."""

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames  # already in wire order (three uint16, then two uint8[8])
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217  # x25 over "PROTOCOL_VERSION " and the field types and names, as mavgen computes it
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int, spec_version_hash, library_version_hash):
        _common.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field, self._instance_offset = self.instance_field, self.instance_offset
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version,
                                     *self.spec_version_hash, *self.library_version_hash)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


#: msgid -> message class, for the messages this module adds.
EXTRA_MESSAGES = {MAVLINK_MSG_ID_PROTOCOL_VERSION: MAVLink_protocol_version_message}
