"""SET_ATTITUDE_TARGET <-> the control vector u = [roll, pitch, yaw_rate, thrust_N].

Decoding reads the fields straight from the payload; encoding *patches* the original frame's
payload bytes and recomputes the CRC (CRC_EXTRA 49), so every field the assist did not mean
to change survives, including the MAVLink 2 extension ``thrust_body`` and type_mask bit 32
that pymavlink 2.4.50's dialect lacks (a decode + re-encode there silently drops them).
Header bytes (sequence, source ids) are kept; a signed frame is re-signed with the key.

Channel conventions (docs/architecture.md: radians, thrust normalised 0..1 by the vehicle's max thrust):

* roll and pitch come from the quaternion (ZYX Euler angles); encoding keeps its yaw;
* yaw rate is ``body_yaw_rate``. When the type_mask says to ignore it (MAVSDK's
  ``set_attitude`` does), the pilot commands a heading instead, and the yaw rate is the
  proportional heading controller ``YAW_P_GAIN * wrap(yaw_sp - yaw)`` on the vehicle's
  yaw; encoding inverts it by moving the quaternion's heading;
* thrust is ``thrust`` * max_thrust, or ``-thrust_body[2]`` * max_thrust when bit 32 is set.
"""

from __future__ import annotations

import struct

import numpy as np

from copilot.rotations import euler_from_quaternion, quaternion_from_euler, wrap_angle

from .dialect import msgid_of, spec
from .errors import WrongMessageError
from .framing import Frame
from .payload import with_payload

__all__ = [
    "SET_ATTITUDE_TARGET",
    "YAW_P_GAIN",
    "attitude_payload",
    "decode_attitude_target",
    "encode_attitude_target",
]

SET_ATTITUDE_TARGET = msgid_of("SET_ATTITUDE_TARGET")
_SPEC = spec(SET_ATTITUDE_TARGET)
_Q = _SPEC.fields["q"].offset
_YAW_RATE = _SPEC.fields["body_yaw_rate"].offset
_THRUST = _SPEC.fields["thrust"].offset
_TYPE_MASK = _SPEC.fields["type_mask"].offset
_THRUST_BODY_Z = _SPEC.length + 8  # extension float[3] thrust_body after the base payload
_FULL_LEN = _SPEC.length + 12

YAW_RATE_IGNORE = 4
THRUST_BODY_SET = 32
YAW_P_GAIN = 2.8  # 1/s, heading error -> yaw-rate command (PX4's MC_YAW_P default)


def _full_payload(frame: Frame) -> bytes:
    return frame.payload.ljust(_FULL_LEN, b"\0")


def decode_attitude_target(frame: Frame, max_thrust: float, yaw: float | None = None) -> np.ndarray:
    """u = [roll, pitch, yaw_rate, thrust_N] of a SET_ATTITUDE_TARGET frame.

    ``yaw`` is the vehicle's current heading (rad), needed when the frame commands a
    heading rather than a yaw rate; without it that yaw rate reads as 0.
    """
    if frame.msgid != SET_ATTITUDE_TARGET:
        raise WrongMessageError(f"message id {frame.msgid} is not SET_ATTITUDE_TARGET ({SET_ATTITUDE_TARGET})")
    p = _full_payload(frame)
    roll, pitch, yaw_sp = euler_from_quaternion(struct.unpack_from("<4f", p, _Q))
    mask = p[_TYPE_MASK]
    if not mask & YAW_RATE_IGNORE:
        yaw_rate = struct.unpack_from("<f", p, _YAW_RATE)[0]
    else:
        yaw_rate = 0.0 if yaw is None else YAW_P_GAIN * wrap_angle(yaw_sp - yaw)
    if mask & THRUST_BODY_SET:
        thrust = -struct.unpack_from("<f", p, _THRUST_BODY_Z)[0]
    else:
        thrust = struct.unpack_from("<f", p, _THRUST)[0]
    return np.array([roll, pitch, yaw_rate, thrust * max_thrust])


def encode_attitude_target(frame: Frame, u, max_thrust: float, yaw: float | None = None, key: bytes | None = None) -> bytes:
    """The bytes of ``frame`` with its command replaced by ``u`` (the inverse of decode).

    A signed frame needs ``key``; the CRC is recomputed and the signature redone.
    """
    return with_payload(frame, attitude_payload(frame, u, max_thrust, yaw), key)


def attitude_payload(frame: Frame, u, max_thrust: float, yaw: float | None = None) -> bytes:
    """The payload of ``frame`` with its command replaced by ``u``: every other field kept."""
    if frame.msgid != SET_ATTITUDE_TARGET:
        raise WrongMessageError(f"message id {frame.msgid} is not SET_ATTITUDE_TARGET ({SET_ATTITUDE_TARGET})")
    roll, pitch, yaw_rate, thrust_n = (float(v) for v in u)
    mask = _full_payload(frame)[_TYPE_MASK]
    plen = max(frame.payload_len, _FULL_LEN if mask & THRUST_BODY_SET else _SPEC.length)
    p = bytearray(frame.payload.ljust(plen, b"\0"))  # un-truncate: every patched field must exist
    yaw_sp = euler_from_quaternion(struct.unpack_from("<4f", p, _Q))[2]
    if not mask & YAW_RATE_IGNORE:
        struct.pack_into("<f", p, _YAW_RATE, yaw_rate)
    elif yaw is not None:
        yaw_sp = wrap_angle(yaw + yaw_rate / YAW_P_GAIN)
    struct.pack_into("<4f", p, _Q, *quaternion_from_euler(roll, pitch, yaw_sp))
    thrust = min(max(thrust_n / max_thrust, 0.0), 1.0)
    if mask & THRUST_BODY_SET:
        struct.pack_into("<f", p, _THRUST_BODY_Z, -thrust)
    else:
        struct.pack_into("<f", p, _THRUST, thrust)
    return bytes(p)

