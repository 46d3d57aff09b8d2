"""The command guard: what a SET_ATTITUDE_TARGET or MANUAL_CONTROL must be before it may reach the vehicle. Pure.

``check_attitude_target(payload)`` judges one command's payload and says whether it goes out
as it is, repaired (with the repaired payload), or not at all, and why. ``check_command(u,
max_thrust)`` does the same for the co-pilot's command vector before it is encoded. The core
(``ProxyCore``) applies both to every SET_ATTITUDE_TARGET it sends the vehicle, in every mode,
and counts the reasons; dropping a command sends nothing in its place, so a pilot whose
commands are all bad is silence to the vehicle and the vehicle's own offboard-loss failsafe
takes over.

What the vehicle can fly follows PX4's ``handle_message_set_attitude_target``
(src/modules/mavlink/mavlink_receiver.cpp): a command is an attitude setpoint (quaternion used)
or, with the attitude ignored, a body-rate setpoint, which needs the roll and pitch rates;
PX4 silently ignores any other mask. Its thrust is ``thrust``, or ``thrust_body`` when
type_mask bit 32 is set on an attitude setpoint; with "throttle ignore" (bit 64) and no
``thrust_body`` PX4 flies it with zero thrust. PX4 uses the quaternion as sent.

Policy (reasons as counted):

* drop ``non_finite``: NaN or inf in any float field, used by the mask or not (no autopilot
  should have to know which ones it may skip);
* drop ``bad_mask``: no attitude and no roll+pitch rates, or no thrust (bit 64 without
  ``thrust_body``);
* drop ``quaternion_norm``: an attitude setpoint whose quaternion norm is off 1 by more than
  ``NEAR_UNIT`` (1e-3, ArduPilot's own limit for accepting one: renormalising such a
  quaternion would guess at the sender's intent, e.g. a corrupted component);
* repair ``quaternion_renormalised``: a norm off 1 by more than ``UNIT`` (1e-5, well above
  float32 rounding of a normalised quaternion, ~2e-7) but within ``NEAR_UNIT``: divided by
  its norm, which moves the attitude by at most ~2e-3 rad;
* repair ``thrust_clamped``: ``thrust`` outside [0, 1], or ``thrust_body`` outside
  [-1, 1] (its z, the multicopter's thrust, outside [-1, 0]), clamped into range.

``check_manual_control(payload)`` judges a pilot's MANUAL_CONTROL: its axes are int16, so
always finite; an axis outside its range (x, y, r in -1000..1000, z in PX4's 0..1000, the
enabled extension axes in -1000..1000) drops the frame as ``axis_range``. ``INT16_MAX`` is
"this axis is invalid" (the MAVLink spec) and passes: the vehicle ignores that axis. Nothing
is repaired: a stick the pilot did not move there must not be guessed at.

Targets need the router's view and are judged by the core (``bad_target``).
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

import numpy as np

from .dialect import msgid_of, spec
from .manual_control import AXIS_RANGES, INVALID

__all__ = ["Verdict", "check_attitude_target", "check_manual_control", "check_rc_channels_override", "check_command", "DROPS", "REPAIRS", "UNIT",
           "NEAR_UNIT"]

_SPEC = spec(msgid_of("SET_ATTITUDE_TARGET"))
_FLOATS = struct.Struct("<4x4f3ff")  # q, body roll/pitch/yaw rate, thrust (after time_boot_ms)
_THRUST = _SPEC.fields["thrust"].offset
_Q = _SPEC.fields["q"].offset
_MASK = _SPEC.fields["type_mask"].offset
_THRUST_BODY = _SPEC.length  # extension float[3] after the base payload
_FULL_LEN = _SPEC.length + 12

ROLL_RATE_IGNORE, PITCH_RATE_IGNORE = 1, 2
THRUST_BODY_SET, THROTTLE_IGNORE, ATTITUDE_IGNORE = 32, 64, 128

UNIT = 1e-5  # |norm - 1| up to this: a unit quaternion, passed as it is
NEAR_UNIT = 1e-3  # up to this: renormalised; beyond: dropped

DROPS = ("non_finite", "bad_shape", "bad_mask", "quaternion_norm", "axis_range", "bad_target", "cannot_resign")
REPAIRS = ("quaternion_renormalised", "thrust_clamped")


class Verdict(NamedTuple):
    drop: str | None  # why the command must not leave, or None
    repairs: tuple[str, ...] = ()  # what was repaired (then ``payload`` holds the result)
    payload: bytes | None = None  # the repaired payload; None: send the original bytes
    attitude: bool = True  # an attitude setpoint (what the co-pilot can blend), not body rates


_PASS = Verdict(None)


def _clamp(v: float, low: float, high: float) -> float:
    return low if v < low else high if v > high else v


def check_attitude_target(payload: bytes) -> Verdict:
    """The guard's verdict on one SET_ATTITUDE_TARGET payload (MAVLink 2 truncation allowed)."""
    p = payload if len(payload) >= _FULL_LEN else payload.ljust(_FULL_LEN, b"\0")
    w, x, y, z, roll_rate, pitch_rate, yaw_rate, thrust = _FLOATS.unpack_from(p)
    body = struct.unpack_from("<3f", p, _THRUST_BODY)
    if not all(map(math.isfinite, (w, x, y, z, roll_rate, pitch_rate, yaw_rate, thrust, *body))):
        return Verdict("non_finite")
    mask = p[_MASK]
    attitude = not mask & ATTITUDE_IGNORE
    uses_body = attitude and bool(mask & THRUST_BODY_SET)
    if not (attitude or not mask & (ROLL_RATE_IGNORE | PITCH_RATE_IGNORE)) or (mask & THROTTLE_IGNORE and not uses_body):
        return Verdict("bad_mask", attitude=attitude)
    repairs, edits = [], {}
    if attitude:
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(norm - 1.0) > NEAR_UNIT:
            return Verdict("quaternion_norm")
        if abs(norm - 1.0) > UNIT:
            repairs.append("quaternion_renormalised")
            edits[_Q] = struct.pack("<4f", w / norm, x / norm, y / norm, z / norm)
    clamped_body = (_clamp(body[0], -1.0, 1.0), _clamp(body[1], -1.0, 1.0), _clamp(body[2], -1.0, 0.0))
    clamped_thrust = _clamp(thrust, 0.0, 1.0)
    if clamped_thrust != thrust or clamped_body != body:
        repairs.append("thrust_clamped")
        edits[_THRUST] = struct.pack("<f", clamped_thrust)
        if clamped_body != body:
            edits[_THRUST_BODY] = struct.pack("<3f", *clamped_body)
    if not repairs:
        return _PASS if attitude else Verdict(None, attitude=False)
    out = bytearray(p if _THRUST_BODY in edits else p[: max(len(payload), _SPEC.length)])
    for offset, data in edits.items():
        out[offset : offset + len(data)] = data
    return Verdict(None, tuple(repairs), bytes(out), attitude)


_MANUAL = struct.Struct("<4h5xB10h")  # x, y, z, r; (buttons, target, buttons2) enabled_extensions, s, t, aux1-6
_MANUAL_LEN = _MANUAL.size
_EXTENSION_RANGE = (-1000, 1000)


def check_manual_control(payload: bytes) -> Verdict:
    """The guard's verdict on one MANUAL_CONTROL payload (MAVLink 2 truncation allowed)."""
    x, y, z, r, enabled, *extensions = _MANUAL.unpack_from(payload.ljust(_MANUAL_LEN, b"\0"))
    checked = [*zip((x, y, z, r), AXIS_RANGES)]
    checked += [(v, _EXTENSION_RANGE) for bit, v in enumerate(extensions) if enabled & (1 << bit)]
    if any(v != INVALID and not low <= v <= high for v, (low, high) in checked):
        return Verdict("axis_range")
    return _PASS


def check_command(u, max_thrust: float, min_thrust: float = 0.0) -> tuple[np.ndarray | None, tuple[str, ...]]:
    """The co-pilot's command u (4,) made safe to encode: ``(u, repairs)``, or ``(None, (reason,))``.

    Its last entry is clamped to [min_thrust, max_thrust] (a climb rate: +-inf, its encoding clamps it).
    """
    u = np.asarray(u, dtype=float)
    if u.shape != (4,):
        return None, ("bad_shape",)
    if not np.isfinite(u).all():
        return None, ("non_finite",)
    thrust = _clamp(float(u[3]), min_thrust, max_thrust)
    if thrust == u[3]:
        return u, ()
    return np.array([u[0], u[1], u[2], thrust]), ("thrust_clamped",)


def check_rc_channels_override(payload: bytes) -> Verdict:
    """RC_CHANNELS_OVERRIDE: every uint16 is legal on the wire (PWM, or the spec's "ignore"/"release"
    values), and the autopilot clamps a PWM to its channel's range; nothing to drop or repair."""
    return _PASS
