"""What the co-pilot knows of the vehicle behind the proxy, sans-IO: who flies it, and what its commands mean.

A ``SET_ATTITUDE_TARGET`` means different things to different autopilots, so the co-pilot reads
the vehicle before it reads a pilot. ``VehicleModel`` folds in the vehicle's HEARTBEAT
(``heartbeat``: autopilot, type, mode) and its parameters (the ``VehicleParams`` the core fills
from every PARAM_VALUE that passes, so a changed parameter changes the decoding at once), and
gives the decoding and encoding of attitude targets and the vehicle's limits (``limits``, the
thrust map's mass, max thrust, tilt and yaw-rate limits, which the MPC and the blend use too).

Flavours (``flavour``):

* ``px4`` (MAV_AUTOPILOT_PX4): ``thrust`` is normalised thrust, the yaw rate ``body_yaw_rate``
  or a heading (``copilot.mavlink.attitude``); hover thrust ``MPC_THR_HOVER``, tilt
  ``MPC_MAN_TILT_MAX`` (deg), yaw rate ``MC_YAWRATE_MAX`` (deg/s: the attitude loop's bound, which
  an offboard command meets; ``MPC_MAN_Y_MAX`` is only full stick), mass ``SIM_MASS`` where the
  vehicle publishes it (the built-in simulator does; a real PX4 does not, and needs none: below).
* ``ardupilot`` (MAV_AUTOPILOT_ARDUPILOTMEGA), as ArduCopter's ``handle_message_set_attitude_target``
  and ``ModeGuided::angle_control_run`` fly it, in GUIDED (4) and GUIDED_NOGPS (20) only:
  ``thrust`` is a climb-rate demand (0.5 holds, 1 climbs at ``WPNAV_SPEED_UP``, 0 descends at
  ``WPNAV_SPEED_DN``, both cm/s) unless ``GUID_OPTIONS`` bit 3 makes it thrust, then boosted by
  1/(cos roll cos pitch) where ``ATC_ANGLE_BOOST`` is on; the heading is always the
  quaternion's, tracked by the angle loop (``ATC_ANG_YAW_P``), with the body rates a feed-forward
  when all three are given (a mask that ignores some but not all of them is refused by
  ArduCopter and read as none here); hover ``MOT_THST_HOVER``, tilt ``ANGLE_MAX``
  (centidegrees), yaw rate ``PILOT_Y_RATE`` (deg/s). ArduPilot sends integer parameters as plain
  floats, not bytewise.
* anything else (another autopilot, a vehicle that is not a multirotor, a mode the flavour does
  not know) is passed through: ``passthrough`` says why, and the co-pilot neither decodes nor
  changes a command.

u_h is ``[roll, pitch, yaw_rate, thrust_N]``; where the vehicle reads the thrust field as a
climb rate, ``vertical`` is ``"climb_rate"`` and u_h's last entry is that climb rate (m/s, up),
as for sticks in PX4's ALTCTL. Thrust in newtons is ``thrust / hover * mass * g``: the thrust map
needs only thrust per weight, so ``max_thrust = mass g / hover`` is consistent with the model's
mass whatever the real one is (and u_h stays on the scale the skill models were trained on);
``/health`` says whether the mass was published or is the model's.

Unknown quantities: what the vehicle does not publish is listed in ``unknown`` (``/health``). The
documented defaults (``copilot.vehicle_defaults``) stand in for them only when the user confirmed
them (``assume_defaults``: ``copilot proxy --assume-vehicle-defaults``); otherwise the co-pilot
passes through and says what it lacks.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from copilot import vehicle_defaults
from copilot.rotations import euler_from_quaternion, quaternion_from_euler, wrap_angle

from .attitude import SET_ATTITUDE_TARGET, attitude_payload, decode_attitude_target
from .dialect import field_reader, msgid_of, spec
from .framing import Frame
from .state import PX4_MAIN_MODES

__all__ = ["ARDUCOPTER_MODES", "ARDUCOPTER_STICK_MODES", "Limits", "VehicleModel", "GUIDED_THRUST_AS_THRUST"]

HEARTBEAT = msgid_of("HEARTBEAT")
_HEARTBEAT = field_reader(HEARTBEAT, ("custom_mode", "type", "autopilot", "base_mode"))
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_INVALID = 3, 12, 8
MULTIROTORS = {2: "quadrotor", 13: "hexarotor", 14: "octorotor", 15: "tricopter", 29: "dodecarotor"}
"""MAV_TYPEs both flavours fly as multirotors with these semantics."""
_AUTOPILOTS = {0: "generic", 3: "ArduPilot", 4: "OpenPilot", 12: "PX4", 13: "SMACCMPilot", 14: "AutoQuad",
               15: "Armazila", 16: "Aerob", 17: "ASLUAV", 18: "SmartAP", 19: "AirRails", 20: "Reflex"}
_TYPES = {0: "generic", 1: "fixed wing", 4: "helicopter", 10: "ground rover", 11: "surface boat", 12: "submarine",
          19: "VTOL", 20: "VTOL", 21: "VTOL", 22: "VTOL"}

ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
                    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
                    17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD",
                    23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE"}
"""ArduCopter's mode numbers (ArduCopter/mode.h ``Mode::Number``), the heartbeat's custom_mode."""
_PX4_OF_ARDUCOPTER = {0: (7, 0), 1: (5, 0), 2: (2, 0), 3: (4, 4), 4: (6, 0), 5: (3, 0), 6: (4, 5), 9: (4, 6),
                      16: (3, 0), 20: (6, 0)}  # ArduCopter mode -> PX4 (main, sub) mode that flies alike
ARDUCOPTER_GUIDED = frozenset((4, 20))  # GUIDED, GUIDED_NOGPS: where ArduCopter flies SET_ATTITUDE_TARGET
ARDUCOPTER_STICK_MODES = {0: "stabilized", 2: "altitude"}
"""ArduCopter mode number (STABILIZE, ALT_HOLD) -> how the co-pilot reads the sticks there (``stick_codec``)."""
GUIDED_THRUST_AS_THRUST = 1 << 3  # GUID_OPTIONS: SET_ATTITUDE_TARGET's thrust is thrust, not a climb rate
ARDUPILOT_YAW_P = 4.5  # ATC_ANG_YAW_P's default, 1/s
_BOOST_FLOOR = 0.1  # ArduPilot's angle boost divides by cos(tilt) no smaller than this

_SPEC = spec(SET_ATTITUDE_TARGET)
_Q, _RATES, _THRUST = _SPEC.fields["q"].offset, _SPEC.fields["body_roll_rate"].offset, _SPEC.fields["thrust"].offset
_MASK = _SPEC.fields["type_mask"].offset
_RATES_IGNORE, _THROTTLE_IGNORE, _ATTITUDE_IGNORE = 7, 64, 128  # type_mask: all body rates, thrust, attitude

PX4_PARAMS = ("MPC_THR_HOVER", "MPC_MAN_TILT_MAX", "MC_YAWRATE_MAX", "SIM_MASS")
ARDUPILOT_PARAMS = ("MOT_THST_HOVER", "ANGLE_MAX", "PILOT_Y_RATE", "GUID_OPTIONS", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN",
                    "ATC_ANGLE_BOOST")
_PARAMS = {"px4": PX4_PARAMS, "ardupilot": ARDUPILOT_PARAMS}
_FLAVOURS = {MAV_AUTOPILOT_PX4: "px4", MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}
_DEFAULTS = {  # ArduCopter's defaults for what is not a limit (``Limits`` holds the limits' defaults)
    "GUID_OPTIONS": 0.0, "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0, "ATC_ANGLE_BOOST": 1.0,
}


@dataclass(frozen=True)
class Limits:
    """The vehicle as the thrust map, the MPC and the blend see it (``copilot.skills.blend.VehicleSpec``'s fields)."""

    mass: float = vehicle_defaults.MASS  # kg
    gravity: float = vehicle_defaults.GRAVITY  # m/s^2
    max_thrust: float = vehicle_defaults.MAX_THRUST  # N at full thrust
    max_tilt: float = vehicle_defaults.MAX_TILT  # rad
    max_yaw_rate: float = vehicle_defaults.MAX_YAW_RATE  # rad/s


class VehicleModel:
    """One vehicle's flavour, parameters and limits; ``params`` is the core's ``VehicleParams.values``.

    ``assume_defaults``: the user confirmed the documented defaults for what the vehicle does not
    publish. ``presume_px4``: the vehicle is the built-in PX4 one, whatever heartbeats say (a core
    driven without a stated model, as the sans-IO tests drive it; the proxy never presumes).
    """

    def __init__(self, params: dict[str, float], *, assume_defaults: bool = False, presume_px4: bool = False,
                 limits: Limits = Limits()):
        self.params, self.assume_defaults, self.defaults = params, assume_defaults, limits
        self.autopilot: int | None = MAV_AUTOPILOT_PX4 if presume_px4 else None
        self.mav_type: int | None = 2 if presume_px4 else None
        self.custom_mode: int | None = None
        self._presumed = presume_px4
        self._custom_enabled = False  # the heartbeat's custom_mode is meant (base_mode says so)
        self._cached: tuple[tuple, Limits | None] | None = None

    # -- input -----------------------------------------------------------------------------
    def heartbeat(self, frame: Frame) -> bool:
        """Fold in the vehicle autopilot's HEARTBEAT; returns whether its autopilot or type changed."""
        custom_mode, mav_type, autopilot, base_mode = _HEARTBEAT(frame.payload)
        if autopilot == MAV_AUTOPILOT_INVALID:
            return False
        self.custom_mode = custom_mode
        if self._presumed:
            return False
        changed = (autopilot, mav_type) != (self.autopilot, self.mav_type)
        self.autopilot, self.mav_type = autopilot, mav_type
        self._custom_enabled = bool(base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        return changed

    # -- what the vehicle is -------------------------------------------------------------------
    @property
    def autopilot(self) -> int | None:
        return self._autopilot

    @autopilot.setter
    def autopilot(self, value: int | None) -> None:
        self._autopilot = value
        self.flavour = None if value is None else _FLAVOURS.get(value, "other")
        """"px4", "ardupilot", "other", or None before the vehicle's first heartbeat."""

    @property
    def param_names(self) -> tuple[str, ...]:
        """The parameters this flavour reads (what the proxy asks the vehicle for after connect)."""
        if self.mav_type not in MULTIROTORS:
            return ()
        return _PARAMS.get(self.flavour, ())

    @property
    def bytewise(self) -> bool:
        """Whether integer parameters travel bytewise in PARAM_VALUE's float (PX4) or as their value (ArduPilot)."""
        return self.flavour != "ardupilot"

    @property
    def unknown(self) -> list[str]:
        """The parameters this flavour needs that the vehicle has not published (yet); a mass is not needed."""
        return [name for name in self.param_names if name not in self.params and name != "SIM_MASS"]

    @property
    def mode_name(self) -> str | None:
        if self.custom_mode is None:
            return None
        if self.flavour == "ardupilot":
            return ARDUCOPTER_MODES.get(self.custom_mode)
        if self.flavour == "px4":
            return PX4_MAIN_MODES.get((self.custom_mode >> 16) & 0xFF)
        return None

    @property
    def passthrough(self) -> str | None:
        """Why the co-pilot must not touch attitude targets now (None: it may read them)."""
        return self._passthrough(sticks=False)

    @property
    def stick_passthrough(self) -> str | None:
        """Why stick frames must pass unread (None: the flavour's stick codec decides; also before a heartbeat)."""
        return None if self.flavour is None else self._passthrough(sticks=True)

    @property
    def announced(self) -> str | None:
        """What the co-pilot says it is off for: the attitude targets' reason, unless the mode flies sticks it reads."""
        if self.flavour == "ardupilot" and self.custom_mode in ARDUCOPTER_STICK_MODES and not self.stick_passthrough:
            return None
        return self.passthrough

    def _passthrough(self, sticks: bool) -> str | None:
        flavour = self.flavour
        if flavour is None:  # confirmed defaults: the built-in PX4 vehicle's semantics until a heartbeat
            return None if self.assume_defaults else "no heartbeat from the vehicle yet"
        if flavour == "other":
            return f"autopilot {_AUTOPILOTS.get(self.autopilot, self.autopilot)}: semantics unknown"
        if self.mav_type not in MULTIROTORS:
            return f"{_TYPES.get(self.mav_type, f'vehicle type {self.mav_type}')}: not a multirotor"
        if self._custom_enabled and self.mode_name is None:
            return f"{flavour} custom mode {self.custom_mode}: unknown"
        if not sticks and flavour == "ardupilot" and self.custom_mode not in ARDUCOPTER_GUIDED:
            return f"{self.mode_name}: ArduCopter ignores targets"
        if self.unknown and not self.assume_defaults:
            return f"not published: {', '.join(self.unknown)} (confirm defaults: --assume-vehicle-defaults)"
        if self.limits is None:
            return "vehicle parameters out of range"
        return None

    @property
    def px4_custom_mode(self) -> int | None:
        """The mode in PX4's custom_mode encoding, the co-pilot's one vocabulary for modes (an ArduCopter
        mode as its PX4 counterpart: GUIDED -> OFFBOARD, STABILIZE -> STABILIZED, ...; None: none)."""
        if self.flavour != "ardupilot" or self.custom_mode is None:
            return self.custom_mode
        main, sub = _PX4_OF_ARDUCOPTER.get(self.custom_mode, (0, 0))
        return main << 16 | sub << 24 if main else None

    def _value(self, name: str) -> float:
        return self.params[name] if name in self.params else _DEFAULTS[name]

    @property
    def vertical(self) -> str:
        """What SET_ATTITUDE_TARGET's thrust asks for: "thrust" or (ArduPilot by default) "climb_rate"."""
        if self.flavour == "ardupilot" and not int(self._value("GUID_OPTIONS")) & GUIDED_THRUST_AS_THRUST:
            return "climb_rate"
        return "thrust"

    @property
    def limits(self) -> Limits | None:
        """The vehicle's limits from its parameters (defaults where it publishes none); None if they are unusable."""
        names = self.param_names
        key = (self.flavour, *(self.params.get(name) for name in names))
        if self._cached is not None and self._cached[0] == key:
            return self._cached[1]
        limits = self._limits() if names else self.defaults
        self._cached = key, limits
        return limits

    def _limits(self) -> Limits | None:
        d, published = self.defaults, self.params
        if self.flavour == "px4":
            hover, tilt, yaw_rate, scale = "MPC_THR_HOVER", "MPC_MAN_TILT_MAX", "MC_YAWRATE_MAX", 1.0
            mass = published.get("SIM_MASS", d.mass)
        else:
            hover, tilt, yaw_rate, scale = "MOT_THST_HOVER", "ANGLE_MAX", "PILOT_Y_RATE", 100.0
            mass = d.mass
        max_thrust = mass * d.gravity / published[hover] if hover in published else d.max_thrust
        max_tilt = math.radians(published[tilt] / scale) if tilt in published else d.max_tilt
        max_yaw_rate = math.radians(published[yaw_rate]) if yaw_rate in published else d.max_yaw_rate
        if not (mass > 0.0 and mass * d.gravity < max_thrust < math.inf and 0.0 < max_tilt < math.pi / 2
                and max_yaw_rate > 0.0):
            return None
        return Limits(mass, d.gravity, max_thrust, max_tilt, max_yaw_rate)

    @property
    def climb_limits(self) -> tuple[float, float]:
        """ArduCopter's (climb, descent) rates at full and zero thrust in GUIDED, m/s."""
        return self._value("WPNAV_SPEED_UP") / 100.0, abs(self._value("WPNAV_SPEED_DN")) / 100.0

    def health(self) -> dict:
        limits = self.limits
        return {
            "autopilot": self.flavour, "type": None if self.mav_type is None else MULTIROTORS.get(
                self.mav_type, _TYPES.get(self.mav_type, str(self.mav_type))),
            "mode": self.mode_name, "vertical": self.vertical, "passthrough": self.passthrough,
            "unknown": self.unknown,
            "assumed": ([] if self.flavour else ["autopilot: px4"]) + self.unknown if self.assume_defaults else [],
            "mass": "published" if "SIM_MASS" in self.params else "the model's: thrust is read per weight",
            "limits": None if limits is None else {
                "mass_kg": limits.mass, "max_thrust_n": round(limits.max_thrust, 4),
                "max_tilt_deg": round(math.degrees(limits.max_tilt), 3),
                "max_yaw_rate_deg_s": round(math.degrees(limits.max_yaw_rate), 3)},
        }

    # -- SET_ATTITUDE_TARGET ---------------------------------------------------------------------
    def decode(self, frame: Frame, yaw: float | None) -> np.ndarray | None:
        """u_h of an attitude target as this vehicle flies it (None: an attitude it would not fly as one)."""
        limits = self.limits
        if self.flavour != "ardupilot":
            return decode_attitude_target(frame, limits.max_thrust, yaw)
        p = frame.payload.ljust(_SPEC.length, b"\0")
        mask = p[_MASK]
        if mask & (_ATTITUDE_IGNORE | _THROTTLE_IGNORE) or (mask & _RATES_IGNORE not in (0, _RATES_IGNORE)):
            return None
        roll, pitch, yaw_sp = euler_from_quaternion(struct.unpack_from("<4f", p, _Q))
        feed_forward = 0.0 if mask & _RATES_IGNORE else struct.unpack_from("<f", p, _RATES + 8)[0]
        heading = 0.0 if yaw is None else ARDUPILOT_YAW_P * wrap_angle(yaw_sp - yaw)
        thrust = struct.unpack_from("<f", p, _THRUST)[0]
        if self.vertical == "thrust":
            last = min(max(thrust, 0.0), 1.0) * limits.max_thrust / self._boost(roll, pitch)
            last = min(last, limits.max_thrust)
        else:
            last = self._climb_rate(thrust)
        return np.array([roll, pitch, feed_forward + heading, last])

    def encode(self, frame: Frame, u, yaw: float | None) -> bytes:
        """The payload of ``frame`` with ``u`` in it, every other field kept (the inverse of ``decode``)."""
        limits = self.limits
        if self.flavour != "ardupilot":
            return attitude_payload(frame, u, limits.max_thrust, yaw)
        roll, pitch, yaw_rate, last = (float(v) for v in u)
        p = bytearray(frame.payload.ljust(_SPEC.length, b"\0"))
        yaw_sp = euler_from_quaternion(struct.unpack_from("<4f", p, _Q))[2]
        if p[_MASK] & _RATES_IGNORE:  # the heading alone turns the vehicle: move it
            if yaw is not None:
                yaw_sp = wrap_angle(yaw + yaw_rate / ARDUPILOT_YAW_P)
        else:  # the heading as the pilot sent it, the rest as feed-forward
            heading = 0.0 if yaw is None else ARDUPILOT_YAW_P * wrap_angle(yaw_sp - yaw)
            struct.pack_into("<f", p, _RATES + 8, yaw_rate - heading)
        struct.pack_into("<4f", p, _Q, *quaternion_from_euler(roll, pitch, yaw_sp))
        struct.pack_into("<f", p, _THRUST, self.thrust_field(last, roll, pitch))
        return bytes(p)

    def thrust_field(self, last: float, roll: float, pitch: float) -> float:
        """ArduCopter: the SET_ATTITUDE_TARGET ``thrust`` (0..1) that asks for u's last entry at this tilt."""
        if self.vertical == "thrust":
            thrust = last * self._boost(roll, pitch) / self.limits.max_thrust
        else:
            thrust = self._thrust_of_climb(last)
        return min(max(thrust, 0.0), 1.0)

    def _boost(self, roll: float, pitch: float) -> float:
        """What ArduPilot's angle boost divides the thrust by (1: no boost)."""
        if not self._value("ATC_ANGLE_BOOST"):
            return 1.0
        return min(max(math.cos(roll) * math.cos(pitch), _BOOST_FLOOR), 1.0)

    def _climb_rate(self, thrust: float) -> float:
        up, down = self.climb_limits
        thrust = min(max(thrust, 0.0), 1.0)
        if thrust == 0.5:
            return 0.0
        return (thrust - 0.5) * 2.0 * (up if thrust > 0.5 else down)

    def _thrust_of_climb(self, climb: float) -> float:
        up, down = self.climb_limits
        return 0.5 + climb / (2.0 * (up if climb > 0.0 else down)) if climb else 0.5
