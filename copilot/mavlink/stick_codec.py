"""The proxy's stick codecs, one per autopilot: a pilot's stick frame <-> u, with the vehicle's own parameters.

The stick semantics are the vehicles' own modules (``sticks.py`` for PX4, ``ardupilot_sticks.py``
for ArduCopter), with the parameters of the vehicle's PARAM_VALUEs; the thrust scale is the
vehicle model's (``Limits.max_thrust``: its hover thrust's), never a command-line constant.
``STICK_CODECS`` maps the vehicle model's flavour to its codec (``stick_codecs()``).

u is the decision core's convention, [roll, pitch, yaw_rate, last]: ``last`` is thrust in
newtons where the throttle is a thrust (PX4's MANUAL/STABILIZED, ArduCopter's STABILIZE:
``"stabilized"``), or a climb rate in m/s, up positive, where it is a climb-rate demand (PX4's
ALTCTL, ArduCopter's ALT_HOLD: ``"altitude"``) that the co-pilot blends as one.

* ``Px4Sticks`` reads MANUAL_CONTROL in PX4's main modes MANUAL (1), STABILIZED (7) and ALTCTL
  (2), as the heartbeat's custom_mode bits 16-23 say. Other modes (OFFBOARD, POSCTL, the auto
  modes) are not read: the vehicle ignores the sticks' attitude there, or flies them through
  its own position loop. The thrust curve is read as airborne (MPC_MANTHR_MIN at low stick):
  the co-pilot assists flights, not the ground run.
* ``ArduCopterSticks`` reads MANUAL_CONTROL and RC_CHANNELS_OVERRIDE in STABILIZE (0) and
  ALT_HOLD (2), through the RC channels ArduCopter maps them onto (``RCMAP_*``, ``RCn_*``). A
  stick channel the frame does not set (INT16_MAX in MANUAL_CONTROL, "ignore" or "release" in an
  override) is not read: the vehicle flies the value it had, or none. Nor is a MANUAL_CONTROL
  with target 0, which ArduCopter ignores.

``read`` gives (u, None) or (None, why not); ``write`` the frame's payload with u in it, every
other field kept, or None when u asks for the sticks the pilot sent (then the pilot's bytes go).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import ardupilot_sticks as ap
from .framing import Frame
from .manual_control import INVALID, MANUAL_CONTROL, axes_payload, manual_target, read_axes
from .rc_override import RC_CHANNELS_OVERRIDE, channel_value, channels_payload, read_channels
from .state import main_mode_name
from .sticks import (
    PARAM_NAMES,
    Altitude,
    Stabilized,
    StickParams,
    axes_from_sticks,
    decode_altitude,
    decode_stabilized,
    encode_altitude,
    encode_stabilized,
    sticks_from_axes,
)
from .vehicle_model import ARDUCOPTER_STICK_MODES, Limits

__all__ = ["ArduCopterSticks", "Px4Sticks", "STICK_MODES", "stick_codecs"]

STICK_MODES = {"manual": "stabilized", "stabilized": "stabilized", "altctl": "altitude"}
"""PX4 main mode -> how the co-pilot reads the sticks there."""


class _Params:
    """The parameters of one codec, rebuilt only when the vehicle's values change."""

    def __init__(self, build: Callable):
        self._build, self._cached = build, None

    def __call__(self, names, values: dict[str, float]):
        key = tuple(values[name] for name in names)
        if self._cached is None or self._cached[0] != key:
            self._cached = key, self._build(values)
        return self._cached[1]


class Px4Sticks:
    """PX4's sticks: MANUAL_CONTROL axes <-> u."""

    inputs = frozenset((MANUAL_CONTROL,))  # PX4 takes an RC override as a radio receiver's: not read here

    def __init__(self):
        self._params = _Params(StickParams.from_params)

    @staticmethod
    def param_names(values: dict[str, float]) -> tuple[str, ...]:
        return PARAM_NAMES

    @staticmethod
    def stick_mode(custom_mode: int | None) -> str | None:
        return STICK_MODES.get(main_mode_name(custom_mode))

    def decode(self, axes, values: dict[str, float], mode: str, max_thrust: float) -> np.ndarray:
        params, sticks = self._params(PARAM_NAMES, values), sticks_from_axes(*axes)
        if mode == "altitude":
            return np.array(decode_altitude(sticks, params))
        roll, pitch, yaw_rate, thrust = decode_stabilized(sticks, params)
        return np.array([roll, pitch, yaw_rate, thrust * max_thrust])

    def encode(self, u, values: dict[str, float], mode: str, max_thrust: float) -> tuple[int, int, int, int]:
        params = self._params(PARAM_NAMES, values)
        roll, pitch, yaw_rate, last = (float(v) for v in u)
        if mode == "altitude":
            sticks = encode_altitude(Altitude(roll, pitch, yaw_rate, last), params)
        else:
            sticks = encode_stabilized(Stabilized(roll, pitch, yaw_rate, last / max_thrust), params)
        return axes_from_sticks(sticks)

    def read(self, frame: Frame, values, mode: str, limits: Limits) -> tuple[np.ndarray | None, str | None]:
        axes = read_axes(frame)
        if INVALID in axes:
            return None, "invalid_axis"
        try:
            return self.decode(axes, values, mode, limits.max_thrust), None
        except ValueError:  # parameters the mapping refuses (MPC_THR_HOVER above MPC_THR_MAX, ...)
            return None, "bad_stick_params"

    def write(self, frame: Frame, u, values, mode: str, limits: Limits) -> bytes | None:
        axes = tuple(self.encode(u, values, mode, limits.max_thrust))
        return None if axes == read_axes(frame) else axes_payload(frame, axes)


class ArduCopterSticks:
    """ArduCopter's sticks: MANUAL_CONTROL axes or RC_CHANNELS_OVERRIDE PWM <-> u."""

    inputs = frozenset((MANUAL_CONTROL, RC_CHANNELS_OVERRIDE))

    def __init__(self):
        self._params = _Params(ap.CopterSticks.from_params)

    @staticmethod
    def param_names(values: dict[str, float]) -> tuple[str, ...]:
        return ap.param_names(values)

    @staticmethod
    def stick_mode(custom_mode: int | None) -> str | None:
        return ARDUCOPTER_STICK_MODES.get(custom_mode)

    def sticks(self, values: dict[str, float]) -> ap.CopterSticks:
        return self._params(ap.param_names(values), values)

    def read(self, frame: Frame, values, mode: str, limits: Limits) -> tuple[np.ndarray | None, str | None]:
        try:
            s = self.sticks(values)
        except ValueError:
            return None, "bad_stick_params"
        if frame.msgid == MANUAL_CONTROL and manual_target(frame.payload) == 0:
            return None, "ignored_by_vehicle"  # ArduCopter takes MANUAL_CONTROL for its own system id only
        pwm = _pwm(frame, s)
        if pwm is None:
            return None, "invalid_axis"
        if mode == "altitude":
            return np.array(ap.decode_althold(pwm, s)), None
        roll, pitch, yaw_rate, thrust = ap.decode_stabilize(pwm, s)
        return np.array([roll, pitch, yaw_rate, thrust * limits.max_thrust]), None

    def write(self, frame: Frame, u, values, mode: str, limits: Limits) -> bytes | None:
        s = self.sticks(values)
        roll, pitch, yaw_rate, last = (float(v) for v in u)
        if mode == "altitude":
            pwm = ap.encode_althold(ap.Attitude(roll, pitch, yaw_rate, last), s)
        else:
            pwm = ap.encode_stabilize(ap.Attitude(roll, pitch, yaw_rate, last / limits.max_thrust), s)
        if pwm == _pwm(frame, s):
            return None
        if frame.msgid == MANUAL_CONTROL:
            return axes_payload(frame, ap.axes_of_pwm(pwm, s))
        return channels_payload(frame, {getattr(s, axis).number: getattr(pwm, axis) for axis in ap.AXES})


def _pwm(frame: Frame, s: ap.CopterSticks) -> ap.Pwm | None:
    """The four sticks' PWM as ArduCopter takes them from ``frame`` (None: one is not set by it)."""
    if frame.msgid == MANUAL_CONTROL:
        return ap.pwm_of_axes(read_axes(frame), s)
    channels = read_channels(frame)
    pwm = [channel_value(channels[c.number - 1], c.number) for c in s.channels]
    return ap.Pwm(*pwm) if all(isinstance(v, int) for v in pwm) else None


def stick_codecs() -> dict[str, Px4Sticks | ArduCopterSticks]:
    """A codec per vehicle flavour (the proxy's ``sticks``)."""
    return {"px4": Px4Sticks(), "ardupilot": ArduCopterSticks()}
