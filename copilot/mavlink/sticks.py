"""PX4's stick semantics for MANUAL_CONTROL, pure: the vehicle flies them, the co-pilot decodes them.

Both sides import this one module, so what the co-pilot believes a stick means is what the
vehicle does with it. Everything here is arithmetic on floats; no MAVLink objects, no I/O.

Wire <-> sticks (PX4 ``MavlinkReceiver::handle_message_manual_control``)::

    sticks = sticks_from_axes(x, y, z, r)     # MANUAL_CONTROL's int16 axes -> Sticks
    x, y, z, r = axes_from_sticks(sticks)     # and back, rounded and clamped

``Sticks`` holds PX4's ``manual_control_setpoint``: ``pitch = x/1000`` (forward +, nose down),
``roll = y/1000`` (right +), ``yaw = r/1000`` (right, clockwise seen from above, +) and
``throttle = z/1000 * 2 - 1``, so the throttle axis 0..1000 becomes -1..1 with 500 in the
middle. Every axis is -1..1. An axis sent as ``INT16_MAX`` is invalid (MAVLink's spec): it
decodes to NaN, and ``Sticks.filled(previous)`` takes the previous value in its place. An axis
outside its range (other than INT16_MAX) decodes clamped; ``axes_in_range`` says whether a
frame's axes were all in range, for callers that count such frames as bad input.

Stabilized (PX4's MANUAL and STABILIZED modes, ``mc_att_control`` ``generate_attitude_setpoint``
and ``throttle_curve``)::

    att = decode_stabilized(sticks, params, landed=False)   # -> Stabilized(roll, pitch, yaw_rate, thrust)
    sticks = encode_stabilized(att, params, landed=False)   # the exact inverse, clamped to range

* roll/pitch: the stick vector ``(roll, pitch) * MPC_MAN_TILT_MAX`` is an axis-angle rotation
  about the horizontal axis perpendicular to the stick direction, limited to MPC_MAN_TILT_MAX
  (sticks outside the unit disk saturate in their direction), then read as ZYX Euler roll and
  pitch (rad). The tilt of the thrust axis is exactly that angle.
* yaw: ``yaw * MPC_MAN_Y_MAX`` is the heading rate (rad/s), linear, no expo.
* thrust (normalised 0..1, times the vehicle's maximum thrust for newtons): MPC_THR_CURVE 0
  maps throttle -1, 0, 1 piecewise linearly to MPC_MANTHR_MIN, MPC_THR_HOVER, MPC_THR_MAX
  (hover at mid stick); MPC_THR_CURVE 1 maps -1..1 linearly to MPC_MANTHR_MIN..MPC_THR_MAX.
  While landed the minimum is 0 instead of MPC_MANTHR_MIN, as in PX4.

``encode_stabilized`` clamps what cannot be flown: a tilt beyond MPC_MAN_TILT_MAX is scaled
down in its direction, a yaw rate to +-MPC_MAN_Y_MAX, the thrust to [min, MPC_THR_MAX]. Within
range, ``decode(encode(att)) == att`` and, for sticks in the unit disk, ``encode(decode(s)) == s``
(to float rounding).

Altitude (PX4's ALTCTL, ``FlightTaskManualAltitude`` with ``Sticks`` and ``math::expo_deadzone``)::

    climb = climb_rate_from_throttle(throttle, params)   # m/s, up positive
    throttle = throttle_from_climb_rate(climb, params)   # the inverse, clamped to range

The throttle stick is a climb-rate demand: ``s = -throttle`` goes through the deadzone
MPC_HOLD_DZ (``|s| <= dz`` is 0, the rest rescaled to reach 1 at full stick) and the expo
MPC_Z_MAN_EXPO (``(1 - e) s + e s^3``), then scales by MPC_Z_VEL_MAX_UP when climbing and
MPC_Z_VEL_MAX_DN when descending. A zero demand (the stick in the deadzone) is PX4's altitude
hold. The inverse of 0 is the centred stick. ``decode_altitude``/``encode_altitude`` do the
whole frame: roll, pitch and yaw as in Stabilized (this simulator's ALTCTL flies them that way;
PX4 maps the tilt through a horizontal acceleration and puts the yaw through an expo, which
differ from Stabilized by a few percent of full stick), thrust replaced by the climb rate.

Parameters: ``StickParams`` (SI units) is built from PX4 parameter values, as the vehicle
publishes them in PARAM_VALUE (degrees, deg/s, normalised, m/s), with ``from_params``; every
name in ``PARAM_NAMES`` must be there (the co-pilot never assumes one). ``StickParams()`` is
PX4's defaults; ``to_params()`` gives the PX4 values back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Mapping, NamedTuple

__all__ = [
    "AXIS_INVALID",
    "PARAM_NAMES",
    "Altitude",
    "Stabilized",
    "StickParams",
    "Sticks",
    "axes_from_sticks",
    "axes_in_range",
    "climb_rate_from_throttle",
    "decode_altitude",
    "decode_stabilized",
    "encode_altitude",
    "encode_stabilized",
    "expo_deadzone",
    "sticks_from_axes",
    "throttle_from_climb_rate",
]

AXIS_INVALID = 32767  # INT16_MAX: "this axis is invalid" in MANUAL_CONTROL
AXIS_SCALE = 1000.0  # x, y, r in -1000..1000, z in 0..1000


@dataclass(frozen=True)
class StickParams:
    """What the sticks mean; defaults are PX4's (v1.15). Field docs name the PX4 parameter."""

    tilt_max: float = math.radians(35.0)  # rad; MPC_MAN_TILT_MAX (deg), full roll/pitch stick
    yaw_rate_max: float = math.radians(150.0)  # rad/s; MPC_MAN_Y_MAX (deg/s), full yaw stick
    thr_hover: float = 0.5  # MPC_THR_HOVER, normalised thrust at mid stick (curve 0)
    thr_min: float = 0.08  # MPC_MANTHR_MIN, normalised thrust at low stick, airborne
    thr_max: float = 1.0  # MPC_THR_MAX, normalised thrust at full stick
    thr_curve: int = 0  # MPC_THR_CURVE: 0 hover-centred, 1 linear
    climb_max: float = 3.0  # m/s; MPC_Z_VEL_MAX_UP, full stick up in ALTCTL
    descent_max: float = 1.5  # m/s; MPC_Z_VEL_MAX_DN, full stick down in ALTCTL
    deadzone: float = 0.1  # MPC_HOLD_DZ, throttle deadzone around mid stick in ALTCTL
    z_expo: float = 0.6  # MPC_Z_MAN_EXPO, expo of the climb-rate curve (0 linear .. 1 cubic)

    def __post_init__(self):
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        bad = [name for name, value in values.items() if not math.isfinite(value)]
        if bad:
            raise ValueError(f"non-finite stick parameter(s): {bad}")
        if not 0.0 < self.tilt_max <= math.pi / 2:
            raise ValueError(f"MPC_MAN_TILT_MAX must be in (0, 90] deg, got {math.degrees(self.tilt_max):g}")
        if self.yaw_rate_max <= 0.0:
            raise ValueError(f"MPC_MAN_Y_MAX must be > 0, got {math.degrees(self.yaw_rate_max):g}")
        if not 0.0 <= self.thr_min < self.thr_hover < self.thr_max <= 1.0:
            raise ValueError(
                "need 0 <= MPC_MANTHR_MIN < MPC_THR_HOVER < MPC_THR_MAX <= 1, got "
                f"{self.thr_min:g}, {self.thr_hover:g}, {self.thr_max:g}"
            )
        if self.thr_curve not in (0, 1):
            raise ValueError(f"MPC_THR_CURVE must be 0 or 1, got {self.thr_curve}")
        if self.climb_max <= 0.0 or self.descent_max <= 0.0:
            raise ValueError("MPC_Z_VEL_MAX_UP and MPC_Z_VEL_MAX_DN must be > 0")
        if not 0.0 <= self.deadzone < 1.0:
            raise ValueError(f"MPC_HOLD_DZ must be in [0, 1), got {self.deadzone:g}")
        if not 0.0 <= self.z_expo <= 1.0:
            raise ValueError(f"MPC_Z_MAN_EXPO must be in [0, 1], got {self.z_expo:g}")

    @classmethod
    def from_params(cls, values: Mapping[str, float]) -> StickParams:
        """PX4 parameter values (PARAM_VALUE units) -> StickParams; ValueError if any is missing or bad."""
        missing = [name for name in PARAM_NAMES if name not in values]
        if missing:
            raise ValueError(f"missing stick parameter(s): {missing}")
        kwargs = {field: convert(float(values[name])) for name, (field, convert, _) in _PARAMS.items()}
        return cls(**kwargs)

    def to_params(self) -> dict[str, float]:
        """The PX4 parameter values (PARAM_VALUE units) these parameters come from."""
        return {name: back(getattr(self, field)) for name, (field, _, back) in _PARAMS.items()}


def _same(value):
    return value


# PX4 name -> (StickParams field, PX4 value -> field, field -> PX4 value)
_PARAMS = {
    "MPC_MAN_TILT_MAX": ("tilt_max", math.radians, math.degrees),
    "MPC_MAN_Y_MAX": ("yaw_rate_max", math.radians, math.degrees),
    "MPC_THR_HOVER": ("thr_hover", _same, _same),
    "MPC_MANTHR_MIN": ("thr_min", _same, _same),
    "MPC_THR_MAX": ("thr_max", _same, _same),
    "MPC_THR_CURVE": ("thr_curve", int, _same),
    "MPC_Z_VEL_MAX_UP": ("climb_max", _same, _same),
    "MPC_Z_VEL_MAX_DN": ("descent_max", _same, _same),
    "MPC_HOLD_DZ": ("deadzone", _same, _same),
    "MPC_Z_MAN_EXPO": ("z_expo", _same, _same),
}

#: The PX4 parameters that define the sticks (the vehicle publishes them; MPC_THR_CURVE is INT32).
PARAM_NAMES = tuple(_PARAMS)


# ---------------------------------------------------------------------------- the wire


@dataclass(frozen=True)
class Sticks:
    """PX4's manual_control_setpoint: every axis -1..1; NaN where the sender marked it invalid."""

    roll: float = 0.0  # right +
    pitch: float = 0.0  # forward (nose down) +
    yaw: float = 0.0  # right (clockwise from above) +
    throttle: float = -1.0  # -1 low .. 1 full; 0 is mid stick

    def filled(self, previous: Sticks) -> Sticks:
        """These sticks with each invalid (NaN) axis taken from ``previous``."""
        return replace(self, **{
            f.name: getattr(previous, f.name) for f in fields(self) if math.isnan(getattr(self, f.name))
        })


def _clamp(value: float, low: float = -1.0, high: float = 1.0) -> float:
    return min(max(value, low), high)


def _axis(value: int, scale: float = 1.0, offset: float = 0.0) -> float:
    return math.nan if value == AXIS_INVALID else _clamp(value / AXIS_SCALE * scale + offset)


def sticks_from_axes(x: int, y: int, z: int, r: int) -> Sticks:
    """MANUAL_CONTROL's x, y, z, r -> Sticks, as PX4's receiver reads them (clamped to range)."""
    return Sticks(roll=_axis(y), pitch=_axis(x), yaw=_axis(r), throttle=_axis(z, 2.0, -1.0))


def axes_in_range(x: int, y: int, z: int, r: int) -> bool:
    """Whether every axis is in its MANUAL_CONTROL range or INT16_MAX (invalid)."""
    def ok(value, low):
        return value == AXIS_INVALID or low <= value <= 1000
    return ok(x, -1000) and ok(y, -1000) and ok(r, -1000) and ok(z, 0)


def _int_axis(value: float, scale: float = 1.0, offset: float = 0.0) -> int:
    if math.isnan(value):
        return AXIS_INVALID
    return round((_clamp(value) - offset) / scale * AXIS_SCALE)


def axes_from_sticks(sticks: Sticks) -> tuple[int, int, int, int]:
    """Sticks -> MANUAL_CONTROL's (x, y, z, r), rounded to the wire's 1/1000 and clamped; NaN -> INT16_MAX."""
    return (
        _int_axis(sticks.pitch),
        _int_axis(sticks.roll),
        _int_axis(sticks.throttle, 2.0, -1.0),
        _int_axis(sticks.yaw),
    )


# ---------------------------------------------------------------------------- stabilized


class Stabilized(NamedTuple):
    """What the attitude controller is given in Stabilized: u with the thrust normalised."""

    roll: float  # rad
    pitch: float  # rad
    yaw_rate: float  # rad/s, heading rate
    thrust: float  # 0..1 of the vehicle's maximum thrust


def _thrust_min(params: StickParams, landed: bool) -> float:
    return 0.0 if landed else params.thr_min


def _thrust_points(params: StickParams, landed: bool) -> tuple[tuple[float, ...], tuple[float, ...]]:
    low = _thrust_min(params, landed)
    if params.thr_curve == 1:
        return (-1.0, 1.0), (low, params.thr_max)
    return (-1.0, 0.0, 1.0), (low, params.thr_hover, params.thr_max)


def _interpolate(value: float, xs: tuple[float, ...], ys: tuple[float, ...]) -> float:
    """Piecewise linear through (xs, ys), xs increasing, clamped at the ends (PX4's interpolateNXY)."""
    value = min(max(value, xs[0]), xs[-1])
    for i in range(len(xs) - 1):
        if value <= xs[i + 1]:
            t = (value - xs[i]) / (xs[i + 1] - xs[i])
            return ys[i] + t * (ys[i + 1] - ys[i])
    return ys[-1]


def decode_stabilized(sticks: Sticks, params: StickParams, *, landed: bool = False) -> Stabilized:
    """Sticks -> (roll, pitch, yaw rate, normalised thrust), as PX4's Stabilized mode flies them."""
    a, b = sticks.roll * params.tilt_max, -sticks.pitch * params.tilt_max  # axis-angle vector (v0, v1)
    tilt = math.hypot(a, b)
    if tilt > params.tilt_max:
        a, b, tilt = a * params.tilt_max / tilt, b * params.tilt_max / tilt, params.tilt_max
    sin_tilt = math.sin(tilt)
    nx, ny = (a / tilt, b / tilt) if tilt > 0.0 else (0.0, 0.0)
    # Rotation about (nx, ny, 0) by tilt: R[2,0] = -ny sin, R[2,1] = nx sin, R[2,2] = cos.
    roll = math.atan2(nx * sin_tilt, math.cos(tilt))
    pitch = math.asin(_clamp(ny * sin_tilt))
    thrust = _interpolate(sticks.throttle, *_thrust_points(params, landed))
    return Stabilized(roll, pitch, sticks.yaw * params.yaw_rate_max, thrust)


def encode_stabilized(att: Stabilized, params: StickParams, *, landed: bool = False) -> Sticks:
    """(roll, pitch, yaw rate, normalised thrust) -> the sticks that fly it, clamped to what can be flown."""
    roll, pitch, yaw_rate, thrust = att
    # Body z in the world at yaw 0 is (-sin p, cos p sin r, cos p cos r) up to sign: its tilt from vertical
    # and direction give the axis-angle vector back.
    s_nx, s_ny = math.cos(pitch) * math.sin(roll), math.sin(pitch)  # nx sin(tilt), ny sin(tilt)
    tilt = math.acos(_clamp(math.cos(roll) * math.cos(pitch)))
    sin_tilt = math.hypot(s_nx, s_ny)
    if sin_tilt > 0.0:
        scale = min(tilt, params.tilt_max) / sin_tilt
        a, b = s_nx * scale, s_ny * scale
    else:
        a = b = 0.0
    xs, ys = _thrust_points(params, landed)
    return Sticks(
        roll=_clamp(a / params.tilt_max),
        pitch=_clamp(-b / params.tilt_max),
        yaw=_clamp(yaw_rate / params.yaw_rate_max),
        throttle=_interpolate(thrust, ys, xs),  # the curve is increasing, so its inverse is too
    )


# ---------------------------------------------------------------------------- altitude


def _expo(value: float, e: float) -> float:
    x = _clamp(value)
    return (1.0 - e) * x + e * x * x * x


def _expo_inverse(value: float, e: float) -> float:
    """The x in [-1, 1] with (1 - e) x + e x^3 = value: the one real root, in the stable sinh form."""
    y = _clamp(value)
    if e < 1e-9:
        return y
    p, q = (1.0 - e) / e, -y / e  # x^3 + p x + q = 0, p >= 0
    if p < 1e-12:
        return math.copysign(abs(y / e) ** (1.0 / 3.0), y)
    k = 2.0 * math.sqrt(p / 3.0)
    return _clamp(-k * math.sinh(math.asinh(1.5 * q / p * math.sqrt(3.0 / p)) / 3.0))


def _deadzone(value: float, dz: float) -> float:
    x = _clamp(value)
    return 0.0 if abs(x) <= dz else (x - math.copysign(dz, x)) / (1.0 - dz)


def _deadzone_inverse(value: float, dz: float) -> float:
    y = _clamp(value)
    return 0.0 if y == 0.0 else math.copysign(abs(y) * (1.0 - dz) + dz, y)


def expo_deadzone(value: float, expo: float, deadzone: float) -> float:
    """PX4's ``math::expo_deadzone``: a stick (-1..1) through the deadzone, then the expo."""
    return _expo(_deadzone(value, deadzone), expo)


def climb_rate_from_throttle(throttle: float, params: StickParams) -> float:
    """ALTCTL's throttle stick (-1..1) -> climb-rate demand, m/s up positive (0: hold altitude)."""
    down = expo_deadzone(-throttle, params.z_expo, params.deadzone)  # PX4's stick z, down positive
    return -down * (params.descent_max if down > 0.0 else params.climb_max)


def throttle_from_climb_rate(climb: float, params: StickParams) -> float:
    """The throttle stick that demands ``climb`` m/s (clamped to MPC_Z_VEL_MAX_UP/DN); 0 for 0."""
    down = -climb / (params.climb_max if climb > 0.0 else params.descent_max)
    return -_deadzone_inverse(_expo_inverse(down, params.z_expo), params.deadzone)


class Altitude(NamedTuple):
    """What ALTCTL flies: Stabilized's tilt and yaw rate, and a climb-rate demand for the throttle."""

    roll: float  # rad
    pitch: float  # rad
    yaw_rate: float  # rad/s
    climb_rate: float  # m/s, up positive


def decode_altitude(sticks: Sticks, params: StickParams) -> Altitude:
    """Sticks -> (roll, pitch, yaw rate, climb rate) in ALTCTL."""
    roll, pitch, yaw_rate, _ = decode_stabilized(replace(sticks, throttle=0.0), params)
    return Altitude(roll, pitch, yaw_rate, climb_rate_from_throttle(sticks.throttle, params))


def encode_altitude(alt: Altitude, params: StickParams) -> Sticks:
    """(roll, pitch, yaw rate, climb rate) -> the ALTCTL sticks that fly it, clamped."""
    tilt = encode_stabilized(Stabilized(alt.roll, alt.pitch, alt.yaw_rate, params.thr_hover), params)
    return replace(tilt, throttle=throttle_from_climb_rate(alt.climb_rate, params))
