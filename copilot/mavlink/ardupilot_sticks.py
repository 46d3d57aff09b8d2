"""ArduCopter's stick semantics, pure: RC channel PWM <-> u, as ArduCopter 4.5 reads its sticks.

Both the ArduPilot flavour of the built-in vehicle (``sim.ardupilot``) and the co-pilot's stick
codec (``copilot.mavlink.stick_codec``) use this one module, so what the co-pilot believes a
stick means is what the vehicle flies. Arithmetic only: no MAVLink objects, no I/O.

The wire. ArduCopter flies RC channels (PWM, microseconds); the four sticks are the channels
``RCMAP_ROLL``, ``RCMAP_PITCH``, ``RCMAP_THROTTLE`` and ``RCMAP_YAW`` (1-based), each with its
``RCn_MIN``, ``RCn_MAX``, ``RCn_TRIM``, ``RCn_DZ`` and ``RCn_REVERSED``.

* RC_CHANNELS_OVERRIDE sets the channels' PWM directly (``pwm_in``), as
  ``GCS_MAVLINK::handle_rc_channels_override`` does: on channels 1-8 UINT16_MAX means "ignore
  this field" and 0 "release the override"; on 9-18 0 and UINT16_MAX mean "ignore" and
  UINT16_MAX - 1 "release". Only a ground station whose system id is ``SYSID_MYGCS`` is heard.
* MANUAL_CONTROL becomes overrides through ``GCS_MAVLINK::manual_override``
  (``pwm_of_axis``/``axis_of_pwm``): y -> roll, x -> pitch (sign flipped), r -> yaw, each
  -1000..1000 onto ``RCn_MIN..RCn_MAX``; z 0..1000 -> throttle. An axis of INT16_MAX releases its
  channel's override. ArduCopter ignores a frame whose z is negative ("Copter doesn't do
  negative thrust"), and one whose target is not its own system id.

Channel -> control value (``RC_Channel``, integer arithmetic as there): roll, pitch and yaw are
angles of +-4500 (``pwm_to_angle_dz_trim``: the deadzone ``RCn_DZ`` around ``RCn_TRIM``),
throttle a range 0..1000 (``pwm_to_range_dz``: ``RCn_DZ`` above ``RCn_MIN``); yaw is read as
the float ``norm_input_dz``.

Control value -> u (``Mode``): roll and pitch through ``rc_input_to_roll_pitch`` (the sticks as
tangents of ``ANGLE_MAX``, the horizontal thrust limited in length to tan ``ANGLE_MAX``, then
Euler angles); yaw rate ``PILOT_Y_RATE`` (deg/s) times ``input_expo(yaw, PILOT_Y_EXPO)``.

* STABILIZE (``get_pilot_desired_throttle``): the throttle, split at mid stick
  (``get_control_mid``), through the expo that puts ``MOT_THST_HOVER`` at mid stick, is the
  thrust demand 0..1 (of full thrust), boosted by 1/(cos roll cos pitch) where
  ``ATC_ANGLE_BOOST`` is on (``set_throttle_out(..., true, ...)``).
* ALT_HOLD (``get_pilot_desired_climb_rate``): the throttle is a climb rate: 0 within ``THR_DZ``
  (control units) of mid stick, then linear to ``PILOT_SPEED_UP`` at full stick and
  ``PILOT_SPEED_DN`` (0: ``PILOT_SPEED_UP``) at zero, cm/s. ALT_HOLD limits the lean to what the
  throttle headroom allows (``get_althold_lean_angle_max_cd``); this reads ``ANGLE_MAX`` there.

MOT_THST_EXPO, MOT_SPIN_MIN/MAX do not enter here: ArduCopter's throttle is a thrust demand
(``MOT_THST_HOVER`` is a thrust too), and the thrust curve turns thrust into motor output only
after it (``AP_MotorsMulticopter::thr_lin``). It matters where the motor outputs
(SERVO_OUTPUT_RAW) or a raw throttle percentage are read; the co-pilot reads neither.

``encode_stabilize``/``encode_althold`` are the inverses, to the nearest PWM microsecond and
clamped to what the sticks can ask; ``decode_*(encode_*(u))`` is u to within one PWM step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

__all__ = [
    "AXES", "AXIS_INVALID", "Channel", "CopterSticks", "Pwm",
    "axes_of_pwm", "axis_of_pwm", "decode_althold", "norm_in", "range_in", "decode_stabilize", "encode_althold", "encode_stabilize",
    "param_names", "pwm_of_axes", "pwm_of_axis",
]

AXIS_INVALID = 32767  # MANUAL_CONTROL's INT16_MAX: releases the channel's override
ANGLE_INPUT_MAX = 4500  # ROLL_PITCH_YAW_INPUT_MAX, centidegrees
THROTTLE_MAX = 1000  # the throttle channel's range
AXES = ("roll", "pitch", "throttle", "yaw")
RCMAP = {"roll": "RCMAP_ROLL", "pitch": "RCMAP_PITCH", "throttle": "RCMAP_THROTTLE", "yaw": "RCMAP_YAW"}
_CHANNEL_PARAMS = ("MIN", "MAX", "TRIM", "DZ", "REVERSED")
COPTER_PARAMS = ("ANGLE_MAX", "PILOT_Y_RATE", "PILOT_Y_EXPO", "MOT_THST_HOVER", "ATC_ANGLE_BOOST", "THR_DZ",
                 "PILOT_SPEED_UP", "PILOT_SPEED_DN")
DEFAULT_DEAD_ZONES = {"roll": 20, "pitch": 20, "throttle": 30, "yaw": 20}  # Copter's set_default_dead_zone
_BOOST_FLOOR = 0.1


def param_names(values: Mapping[str, float]) -> tuple[str, ...]:
    """The parameters the sticks need: RCMAP first, then the mapped channels' (known once RCMAP is)."""
    names = list(RCMAP.values()) + list(COPTER_PARAMS)
    for key in RCMAP.values():
        if key in values:
            names += [f"RC{int(values[key])}_{suffix}" for suffix in _CHANNEL_PARAMS]
    return tuple(names)


@dataclass(frozen=True)
class Channel:
    """One RC input channel's calibration (``RCn_*``), PWM microseconds."""

    number: int  # 1-based
    min: int = 1100
    max: int = 1900
    trim: int = 1500
    dead_zone: int = 0
    reversed: bool = False

    def __post_init__(self):
        if not 1 <= self.number <= 16:
            raise ValueError(f"RCMAP names channel {self.number}: ArduCopter has 1..16")
        if not (800 <= self.min < self.trim < self.max <= 2200):
            raise ValueError(f"RC{self.number}: need 800 <= MIN < TRIM < MAX <= 2200, got "
                             f"{self.min}, {self.trim}, {self.max}")
        if not 0 <= self.dead_zone < min(self.trim - self.min, self.max - self.trim):
            raise ValueError(f"RC{self.number}_DZ {self.dead_zone} leaves no stick travel")


@dataclass(frozen=True)
class CopterSticks:
    """What ArduCopter's sticks mean: its RC calibration and pilot parameters, in SI units."""

    roll: Channel = Channel(1, dead_zone=20)
    pitch: Channel = Channel(2, dead_zone=20)
    throttle: Channel = Channel(3, dead_zone=30)
    yaw: Channel = Channel(4, dead_zone=20)
    angle_max: float = math.radians(30.0)  # rad; ANGLE_MAX (centidegrees)
    yaw_rate_max: float = math.radians(202.5)  # rad/s; PILOT_Y_RATE (deg/s)
    yaw_expo: float = 0.0  # PILOT_Y_EXPO
    hover: float = 0.35  # MOT_THST_HOVER, thrust 0..1
    angle_boost: bool = True  # ATC_ANGLE_BOOST
    throttle_deadzone: int = 100  # THR_DZ, throttle control units (0..1000)
    climb_max: float = 2.5  # m/s; PILOT_SPEED_UP (cm/s)
    descent_max: float = 2.5  # m/s; PILOT_SPEED_DN (cm/s; 0: PILOT_SPEED_UP)

    def __post_init__(self):
        if len({c.number for c in self.channels}) != 4:
            raise ValueError("RCMAP_ROLL, _PITCH, _THROTTLE and _YAW must name four different channels")
        if not 0.0 < self.angle_max <= math.radians(85.0):
            raise ValueError(f"ANGLE_MAX must be in (0, 8500] cdeg, got {math.degrees(self.angle_max) * 100:g}")
        if self.yaw_rate_max <= 0.0 or not 0.0 <= self.yaw_expo < 0.95:
            raise ValueError("need PILOT_Y_RATE > 0 and PILOT_Y_EXPO in [0, 0.95)")
        if not 0.0 < self.hover < 1.0:
            raise ValueError(f"MOT_THST_HOVER must be in (0, 1), got {self.hover:g}")
        if not 0 <= self.throttle_deadzone <= 400:
            raise ValueError(f"THR_DZ must be in 0..400, got {self.throttle_deadzone}")
        if self.climb_max <= 0.0 or self.descent_max <= 0.0:
            raise ValueError("need PILOT_SPEED_UP > 0 (and PILOT_SPEED_DN >= 0)")

    @property
    def channels(self) -> tuple[Channel, Channel, Channel, Channel]:
        return self.roll, self.pitch, self.throttle, self.yaw

    @classmethod
    def from_params(cls, values: Mapping[str, float]) -> CopterSticks:
        """ArduCopter parameter values (PARAM_VALUE units) -> CopterSticks; ValueError if one is missing or bad."""
        missing = [name for name in param_names(values) if name not in values]
        if missing:
            raise ValueError(f"missing stick parameter(s): {missing}")
        for name in param_names(values):
            if not math.isfinite(values[name]):
                raise ValueError(f"{name} is not finite")

        def channel(axis: str) -> Channel:
            n = int(values[RCMAP[axis]])
            get = {suffix: int(round(values[f"RC{n}_{suffix}"])) for suffix in _CHANNEL_PARAMS}
            return Channel(n, get["MIN"], get["MAX"], get["TRIM"], get["DZ"], bool(get["REVERSED"]))

        up = values["PILOT_SPEED_UP"] / 100.0
        down = abs(values["PILOT_SPEED_DN"]) / 100.0 or up
        return cls(*(channel(axis) for axis in AXES), math.radians(values["ANGLE_MAX"] / 100.0),
                   math.radians(values["PILOT_Y_RATE"]), values["PILOT_Y_EXPO"], values["MOT_THST_HOVER"],
                   bool(values["ATC_ANGLE_BOOST"]), int(round(values["THR_DZ"])), up, down)


class Pwm(NamedTuple):
    """The four sticks' PWM, in ``AXES`` order."""

    roll: int
    pitch: int
    throttle: int
    yaw: int


# ---------------------------------------------------------------------------- MANUAL_CONTROL


def _trunc_div(a: int, b: int) -> int:
    """C's integer division (toward zero)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def _axis_scale(axis: str) -> tuple[int, int, bool]:
    """manual_override's (offset, scaler, sign flipped) for one stick."""
    return (0, 1000, False) if axis == "throttle" else (1000, 2000, axis == "pitch")


def pwm_of_axis(value: int, channel: Channel, axis: str) -> int:
    """A MANUAL_CONTROL axis as the PWM override ArduCopter sets (``manual_override``); 0: released."""
    if value == AXIS_INVALID:
        return 0
    offset, scaler, flipped = _axis_scale(axis)
    value = -value if flipped else value
    return int(channel.min + (channel.max - channel.min) * (value + offset) / scaler)  # int16 cast: truncation


def axis_of_pwm(pwm: int, channel: Channel, axis: str) -> int:
    """The MANUAL_CONTROL axis value that ArduCopter turns into ``pwm`` (clamped to the channel)."""
    offset, scaler, flipped = _axis_scale(axis)
    pwm = min(max(pwm, channel.min), channel.max)
    value = math.ceil((pwm - channel.min) * scaler / (channel.max - channel.min) - 1e-9) - offset
    low = 0 if axis == "throttle" else -1000
    value = min(max(value, low), 1000)
    return -value if flipped else value


_WIRE_ORDER = ("pitch", "roll", "throttle", "yaw")  # MANUAL_CONTROL's x, y, z, r


def axes_of_pwm(pwm: Pwm, s: CopterSticks) -> tuple[int, int, int, int]:
    """MANUAL_CONTROL's (x, y, z, r) that set the sticks to ``pwm``."""
    return tuple(axis_of_pwm(getattr(pwm, axis), getattr(s, axis), axis) for axis in _WIRE_ORDER)


def pwm_of_axes(axes: tuple[int, int, int, int], s: CopterSticks) -> Pwm | None:
    """The sticks' PWM that MANUAL_CONTROL's (x, y, z, r) set (None: an axis is INT16_MAX, its channel released)."""
    if AXIS_INVALID in axes:
        return None
    by_axis = dict(zip(_WIRE_ORDER, axes))
    return Pwm(*(pwm_of_axis(by_axis[axis], getattr(s, axis), axis) for axis in AXES))


# ---------------------------------------------------------------------------- channel -> control value


def _angle_in(pwm: int, c: Channel) -> int:
    """RC_Channel::pwm_to_angle_dz_trim: -4500..4500."""
    high, low = c.trim + c.dead_zone, c.trim - c.dead_zone
    sign = -1 if c.reversed else 1
    r = min(max(pwm, c.min), c.max)
    if r > high and c.max != high:
        return _trunc_div(sign * ANGLE_INPUT_MAX * (r - high), c.max - high)
    if r < low and low != c.min:
        return _trunc_div(sign * ANGLE_INPUT_MAX * (r - low), low - c.min)
    return 0


def _pwm_of_angle(value: float, c: Channel) -> int:
    """The PWM whose ``_angle_in`` is nearest ``value`` (the inverse, to a microsecond)."""
    value = (-value if c.reversed else value) / ANGLE_INPUT_MAX
    value = min(max(value, -1.0), 1.0)
    if value > 0.0:
        return round(c.trim + c.dead_zone + value * (c.max - c.trim - c.dead_zone))
    if value < 0.0:
        return round(c.trim - c.dead_zone + value * (c.trim - c.dead_zone - c.min))
    return c.trim


def norm_in(pwm: int, c: Channel) -> float:
    """RC_Channel::norm_input_dz: -1..1, float."""
    low, high = c.trim - c.dead_zone, c.trim + c.dead_zone
    sign = -1.0 if c.reversed else 1.0
    if pwm < low and low > c.min:
        value = sign * (pwm - low) / (low - c.min)
    elif pwm > high and c.max > high:
        value = sign * (pwm - high) / (c.max - high)
    else:
        value = 0.0
    return min(max(value, -1.0), 1.0)


def _pwm_of_norm(value: float, c: Channel) -> int:
    return _pwm_of_angle(value * ANGLE_INPUT_MAX, c)  # the same breakpoints, float instead of int


def range_in(pwm: int, c: Channel) -> int:
    """RC_Channel::pwm_to_range_dz: 0..1000."""
    r = min(max(pwm, c.min), c.max)
    if c.reversed:
        r = c.max - (r - c.min)
    low = c.min + c.dead_zone
    return _trunc_div(THROTTLE_MAX * (r - low), c.max - low) if r > low else 0


def _pwm_of_range(value: float, c: Channel) -> int:
    low = c.min + c.dead_zone
    value = min(max(value, 0.0), THROTTLE_MAX)
    r = round(low + value * (c.max - low) / THROTTLE_MAX) if value > 0.0 else c.min
    return c.max - (r - c.min) if c.reversed else r


def _throttle_mid(c: Channel) -> int:
    """RC_Channel::get_control_mid, the throttle's mid stick in control units (Copter::get_throttle_mid)."""
    low = c.min + c.dead_zone
    mid = _trunc_div(THROTTLE_MAX * ((c.min + c.max) // 2 - low), c.max - low)
    return mid if mid > 0 else 500


# ---------------------------------------------------------------------------- control value -> u


def _lean(roll_in: int, pitch_in: int, s: CopterSticks) -> tuple[float, float]:
    """rc_input_to_roll_pitch with the angle limit ANGLE_MAX: Euler roll, pitch (rad)."""
    x = -math.tan(s.angle_max * pitch_in / ANGLE_INPUT_MAX)
    y = math.tan(s.angle_max * roll_in / ANGLE_INPUT_MAX)
    limit, length = math.tan(s.angle_max), math.hypot(x, y)
    if length > limit:
        x, y = x * limit / length, y * limit / length
    pitch = -math.atan(x)
    return math.atan(math.cos(pitch) * y), pitch


def _lean_in(roll: float, pitch: float, s: CopterSticks) -> tuple[float, float]:
    """The (roll, pitch) control values (-4500..4500, float) that ask for ``roll``, ``pitch`` (limited)."""
    limit = math.tan(s.angle_max)
    x, y = -math.tan(pitch), math.tan(roll) / math.cos(pitch)
    length = math.hypot(x, y)
    if length > limit:
        x, y = x * limit / length, y * limit / length
    to_in = ANGLE_INPUT_MAX / s.angle_max
    return math.atan(y) * to_in, math.atan(-x) * to_in


def _yaw_rate(pwm: int, s: CopterSticks) -> float:
    x, e = norm_in(pwm, s.yaw), s.yaw_expo
    return s.yaw_rate_max * (1.0 - e) * x / (1.0 - e * abs(x))  # input_expo


def _yaw_norm(yaw_rate: float, s: CopterSticks) -> float:
    y, e = min(max(yaw_rate / s.yaw_rate_max, -1.0), 1.0), s.yaw_expo
    return y / ((1.0 - e) + e * abs(y))


def _throttle_expo(s: CopterSticks) -> float:
    return min(max(-(s.hover - 0.5) / 0.375, -0.5), 1.0)


def _thrust_of_stick(t: float, e: float) -> float:
    return t * (1.0 - e) + e * t * t * t


def _throttle(control: int, s: CopterSticks) -> float:
    """get_pilot_desired_throttle: the thrust demand 0..1 of a throttle control value."""
    mid, control = _throttle_mid(s.throttle), min(max(control, 0), THROTTLE_MAX)
    t = control * 0.5 / mid if control < mid else 0.5 + (control - mid) * 0.5 / (THROTTLE_MAX - mid)
    return _thrust_of_stick(t, _throttle_expo(s))


def _throttle_in(thrust: float, s: CopterSticks) -> float:
    """The throttle control value (float) whose demand is ``thrust`` (clamped to 0..1); the expo is monotone."""
    thrust, e = min(max(thrust, 0.0), 1.0), _throttle_expo(s)
    low, high = 0.0, 1.0
    for _ in range(50):
        t = 0.5 * (low + high)
        low, high = (t, high) if _thrust_of_stick(t, e) < thrust else (low, t)
    t, mid = 0.5 * (low + high), _throttle_mid(s.throttle)
    return t * mid / 0.5 if t < 0.5 else mid + (t - 0.5) * (THROTTLE_MAX - mid) / 0.5


def _climb_rate(control: int, s: CopterSticks) -> float:
    """get_pilot_desired_climb_rate, m/s up."""
    mid, control = _throttle_mid(s.throttle), min(max(control, 0), THROTTLE_MAX)
    top, bottom = mid + s.throttle_deadzone, mid - s.throttle_deadzone
    if control < bottom:
        return s.descent_max * (control - bottom) / bottom
    if control > top:
        return s.climb_max * (control - top) / (THROTTLE_MAX - top)
    return 0.0


def _climb_in(climb: float, s: CopterSticks) -> float:
    mid = _throttle_mid(s.throttle)
    top, bottom = mid + s.throttle_deadzone, mid - s.throttle_deadzone
    if climb > 0.0:
        return top + min(climb / s.climb_max, 1.0) * (THROTTLE_MAX - top)
    if climb < 0.0:
        return bottom + max(climb / s.descent_max, -1.0) * bottom
    return float(mid)


def _boost(roll: float, pitch: float, s: CopterSticks) -> float:
    """What the angle boost divides the thrust by (1: none)."""
    return min(max(math.cos(roll) * math.cos(pitch), _BOOST_FLOOR), 1.0) if s.angle_boost else 1.0


class Attitude(NamedTuple):
    """u as ArduCopter flies the sticks: the last entry thrust 0..1 (STABILIZE) or a climb rate (ALT_HOLD)."""

    roll: float  # rad
    pitch: float  # rad
    yaw_rate: float  # rad/s
    last: float  # STABILIZE: thrust, 0..1 of full thrust, angle boost included; ALT_HOLD: climb rate, m/s up


def _tilt_and_yaw(pwm: Pwm, s: CopterSticks) -> tuple[float, float, float]:
    roll, pitch = _lean(_angle_in(pwm.roll, s.roll), _angle_in(pwm.pitch, s.pitch), s)
    return roll, pitch, _yaw_rate(pwm.yaw, s)


def decode_stabilize(pwm: Pwm, s: CopterSticks) -> Attitude:
    """STABILIZE: the sticks' PWM -> (roll, pitch, yaw rate, boosted thrust 0..1)."""
    roll, pitch, yaw_rate = _tilt_and_yaw(pwm, s)
    thrust = _throttle(range_in(pwm.throttle, s.throttle), s) / _boost(roll, pitch, s)
    return Attitude(roll, pitch, yaw_rate, min(thrust, 1.0))


def decode_althold(pwm: Pwm, s: CopterSticks) -> Attitude:
    """ALT_HOLD: the sticks' PWM -> (roll, pitch, yaw rate, climb rate m/s)."""
    return Attitude(*_tilt_and_yaw(pwm, s), _climb_rate(range_in(pwm.throttle, s.throttle), s))


def _encode(att: Attitude, throttle_in: float, s: CopterSticks) -> Pwm:
    roll_in, pitch_in = _lean_in(att.roll, att.pitch, s)
    return Pwm(_pwm_of_angle(roll_in, s.roll), _pwm_of_angle(pitch_in, s.pitch),
               _pwm_of_range(throttle_in, s.throttle), _pwm_of_norm(_yaw_norm(att.yaw_rate, s), s.yaw))


def encode_stabilize(att: Attitude, s: CopterSticks) -> Pwm:
    """The STABILIZE sticks (PWM) that fly ``att``, clamped to what they can ask."""
    roll, pitch = _lean(*(round(v) for v in _lean_in(att.roll, att.pitch, s)), s)
    return _encode(att, _throttle_in(att.last * _boost(roll, pitch, s), s), s)


def encode_althold(att: Attitude, s: CopterSticks) -> Pwm:
    """The ALT_HOLD sticks (PWM) that fly ``att``, clamped to what they can ask."""
    return _encode(att, _climb_in(att.last, s), s)
