"""The vehicle's parameters as its PARAM_VALUE frames tell them, sans-IO.

Every PARAM_VALUE the vehicle's autopilot sends (to a ground station's list download, an
answer to anyone's PARAM_REQUEST_READ, a PARAM_SET echo) passes the proxy; ``update`` keeps
the value it carries, so the co-pilot reads the sticks with the vehicle's *own* settings and
never with assumed ones. Integer parameters travel bytewise in the float field (PX4's and the
built-in vehicle's encoding, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) and are decoded so,
unless ``bytewise`` is off: ArduPilot sends an integer's value as the float itself.
``request_read(name)`` is the payload of the PARAM_REQUEST_READ that asks for one.
"""

from __future__ import annotations

import struct

from .dialect import field_reader, msgid_of, spec
from .framing import Frame

__all__ = ["PARAM_VALUE", "PARAM_REQUEST_READ", "VehicleParams", "request_read"]

PARAM_VALUE = msgid_of("PARAM_VALUE")
PARAM_REQUEST_READ = msgid_of("PARAM_REQUEST_READ")
_READ = field_reader(PARAM_VALUE, ("param_value", "param_id", "param_type"))
_REQUEST_LEN = spec(PARAM_REQUEST_READ).length
_BYTEWISE = {1: "B", 2: "b", 3: "H", 4: "h", 5: "I", 6: "i"}  # MAV_PARAM_TYPE -> its bytes at the float's start
MAV_PARAM_TYPE_REAL32 = 9


class VehicleParams:
    """name -> value of one vehicle's autopilot parameters, learnt from what it sends."""

    def __init__(self, sysid: int = 1):
        self.sysid = sysid
        self.values: dict[str, float] = {}
        self.bytewise = True  # integers travel bytewise in the float (PX4), or as its value (ArduPilot)

    def update(self, frame: Frame) -> bool:
        """Fold in a PARAM_VALUE from our vehicle; returns whether it was one."""
        if frame.msgid != PARAM_VALUE or frame.sysid != self.sysid:
            return False
        value, raw_id, kind = _READ(frame.payload)
        name = raw_id.split(b"\0", 1)[0].decode("ascii", "replace")
        if self.bytewise and kind in _BYTEWISE:
            value = struct.unpack_from("<" + _BYTEWISE[kind], struct.pack("<f", value))[0]
        self.values[name] = float(value)
        return True

    def missing(self, names) -> list[str]:
        """Those of ``names`` not heard yet, in order."""
        return [n for n in names if n not in self.values]


def request_read(name: str, target: tuple[int, int]) -> bytes:
    """The payload of a PARAM_REQUEST_READ for ``name`` (by id: param_index -1) to ``target``."""
    return struct.pack("<hBB16s", -1, *target, name.encode("ascii")).ljust(_REQUEST_LEN, b"\0")
