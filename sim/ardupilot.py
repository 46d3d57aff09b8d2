"""The built-in vehicle as an ArduCopter, sans-IO: the same dynamics and links, ArduPilot's wire and semantics.

``ArduCopter`` is ``sim.vehicle.Vehicle`` with what ArduPilot does differently, in outline
(``copilot sim --autopilot ardupilot``, ``copilot demo --autopilot ardupilot``):

* HEARTBEAT: ``MAV_AUTOPILOT_ARDUPILOTMEGA``, quadrotor, ``custom_mode`` the ArduCopter mode
  number (``ARDUCOPTER_MODES``), base_mode CUSTOM_MODE | STABILIZE | MANUAL_INPUT (always, as
  ArduCopter sets it), GUIDED where a position controller flies, ARMED. MAVProxy and MAVSDK
  take it for an ArduCopter and name its modes.
* Modes: STABILIZE (0), ALT_HOLD (2), GUIDED (4), LOITER (5), RTL (6), LAND (9), POSHOLD (16)
  and GUIDED_NOGPS (20), set by ``MAV_CMD_DO_SET_MODE`` (param 2 the mode number) or SET_MODE.
  LOITER flies as the PX4 flavour's HOLD, POSHOLD as POSCTL (from the sticks read as PX4's).
  GUIDED needs no setpoint stream to enter: it holds position.
* Sticks (``copilot.mavlink.ardupilot_sticks``, the co-pilot's decoding too): MANUAL_CONTROL
  and RC_CHANNELS_OVERRIDE set RC channel overrides, as ArduCopter's GCS handlers do, heard only
  from the ground station ``SYSID_MYGCS`` (255); MANUAL_CONTROL must target this system, and one
  with a negative z is ignored. An override lasts ``RC_OVERRIDE_TIME`` s. STABILIZE flies the
  sticks' lean, yaw rate and thrust demand (boosted), ALT_HOLD the lean and yaw rate with the
  throttle a climb-rate demand (the PX4 flavour's altitude law; ``PILOT_ACCEL_Z`` and the
  throttle-headroom lean limit are not modelled). Entering or arming in them needs RC (all four
  stick channels overridden, a stick frame within ``RC_FS_TIMEOUT`` s); arming needs the throttle
  at zero in STABILIZE and not above the deadband in ALT_HOLD ("Arm: Throttle too high"), and
  not below ``FS_THR_VALUE``.
* Radio failsafe (outline): in STABILIZE or ALT_HOLD, armed, no RC as above or the throttle PWM
  below ``FS_THR_VALUE`` -> ``FS_THR_ENABLE``'s action (1 RTL, 3 LAND; 0 none), and a vehicle
  that never left the ground disarms, with a STATUSTEXT.
* SET_ATTITUDE_TARGET in GUIDED and GUIDED_NOGPS only, as ``copilot.mavlink.vehicle_model``
  reads it (the co-pilot's decoding is this vehicle's, one module for both): the quaternion's
  roll and pitch, limited together to ``ANGLE_MAX``; the heading tracked by the angle loop
  (``ATC_ANG_YAW_P``) with ``body_yaw_rate`` as feed-forward when all body rates are given; the
  thrust field a climb rate flown by the altitude loop, or with ``GUID_OPTIONS`` bit 3 the
  thrust, boosted by 1/(cos roll cos pitch) (``ATC_ANGLE_BOOST``). A mask ArduCopter refuses
  (thrust or attitude ignored, some body rates ignored but not all) is dropped and counted.
  On the ground the motors idle until the target asks to climb (ArduCopter's land-complete rule).
* Failsafe: no attitude target for ``GUID_TIMEOUT`` s levels the vehicle and holds its
  altitude (it stays in GUIDED, as ArduCopter does, and says so once).
* Parameters: ArduCopter's ``GUID_OPTIONS``, ``ANGLE_MAX`` (centidegrees), ``MOT_THST_HOVER``,
  ``PILOT_Y_RATE`` (deg/s), ``WPNAV_SPEED_UP``/``_DN`` (cm/s), ``GUID_TIMEOUT``,
  ``ATC_ANGLE_BOOST``, ``ATC_ANG_YAW_P``, the sticks' (``RCMAP_*``, ``RC1``-``RC4`` ``_MIN``/``_MAX``/
  ``_TRIM``/``_DZ``/``_REVERSED``, ``PILOT_Y_EXPO``, ``THR_DZ``, ``PILOT_SPEED_UP``/``_DN``) and the
  radio's (``SYSID_MYGCS``, ``RC_OVERRIDE_TIME``, ``RC_FS_TIMEOUT``, ``FS_THR_ENABLE``,
  ``FS_THR_VALUE``) beside the PX4 flavour's, integers sent as plain floats (ArduPilot's encoding,
  not PX4's bytewise one). A value that leaves the sticks unflyable is refused and said.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from copilot.mavlink import ardupilot_sticks as ap_sticks
from copilot.mavlink.framing import parse_frame
from copilot.mavlink.params import VehicleParams
from copilot.mavlink.rc_override import IGNORE, RELEASE, channel_value
from copilot.mavlink.sticks import Sticks
from copilot.mavlink.vehicle_model import (
    ARDUCOPTER_GUIDED,
    ARDUCOPTER_MODES,
    ARDUCOPTER_STICK_MODES,
    Limits,
    VehicleModel,
)
from copilot.rotations import euler_from_quaternion, quaternion_from_euler, wrap_angle
from sim.control import VEL_GAIN, hold_velocity, track_velocity
from sim.vehicle import CommandRejected, FlightMode, Vehicle, _Param, _Rejected

__all__ = ["ArduCopter", "ARDUCOPTER_MODES"]

_FLOWN_AS = {0: FlightMode.STABILIZED, 2: FlightMode.ALTCTL, 4: FlightMode.OFFBOARD, 5: FlightMode.HOLD,
             6: FlightMode.RETURN, 9: FlightMode.LAND, 16: FlightMode.POSCTL, 20: FlightMode.OFFBOARD}
_NUMBER = {FlightMode.STABILIZED: 0, FlightMode.MANUAL: 0, FlightMode.ALTCTL: 2, FlightMode.OFFBOARD: 4,
           FlightMode.TAKEOFF: 4, FlightMode.HOLD: 5, FlightMode.RETURN: 6, FlightMode.LAND: 9, FlightMode.POSCTL: 16}
RADIO_FAILSAFE_ACTIONS = {0: None, 1: FlightMode.RETURN, 3: FlightMode.LAND}  # FS_THR_ENABLE (those modelled)
_POSITION_CONTROLLED = frozenset((FlightMode.HOLD, FlightMode.RETURN, FlightMode.LAND, FlightMode.POSCTL,
                                  FlightMode.TAKEOFF))


class ArduCopter(Vehicle):
    """One simulated ArduCopter; see the module docstring. ``guid_options``: GUID_OPTIONS at boot."""

    _handlers = dict(Vehicle._handlers)
    version = (4, 5, 7)  # the ArduCopter release the semantics follow
    capabilities = (  # ArduCopter's: parameters as C casts, not bytewise
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    )

    def __init__(self, *args, guid_options: int = 0, **kwargs):
        self._guid_options, self._next_number = guid_options, None  # the mode number a command asked for
        self._overrides: dict[int, tuple[int, float]] = {}  # RC channel -> (PWM, when set); PWM 0: released
        super().__init__(*args, **kwargs)
        self.mode_number = 5  # LOITER, as the PX4 flavour boots in HOLD
        self._reads = VehicleParams(self.system_id)  # what the co-pilot would read: the model's parameters
        self._reads.bytewise = False
        p = self.params
        self.model = VehicleModel(self._reads.values, limits=Limits(p.mass, p.gravity, p.max_thrust, p.max_tilt,
                                                                    p.max_yaw_rate))
        self.model.autopilot, self.model.mav_type = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_TYPE_QUADROTOR
        self._learn_params()
        self.climb_demand: float | None = None  # m/s up, the latest target's in climb-rate GUIDED
        self._angle: tuple | None = None  # (roll, pitch, yaw_sp, feed_forward, vertical, use_thrust) of the target
        self._timed_out = False

    # -- parameters ---------------------------------------------------------------------------
    def _make_params(self) -> dict[str, _Param]:
        table = super()._make_params()
        p = self.params
        read_only = {  # the physics' and its loops' own
            "MOT_THST_HOVER": (p.hover_thrust / p.max_thrust, False),
            "ATC_ANG_YAW_P": (4.5, False),
            "FRAME_CLASS": (1, True),  # quad
        }
        writable = {
            "GUID_OPTIONS": (self._guid_options, True),
            "ANGLE_MAX": (round(math.degrees(p.max_tilt) * 100.0), True),
            "PILOT_Y_RATE": (math.degrees(p.max_yaw_rate), False),
            "WPNAV_SPEED_UP": (250.0, False),
            "WPNAV_SPEED_DN": (150.0, False),
            "GUID_TIMEOUT": (3.0, False),
            "ATC_ANGLE_BOOST": (1, True),
        }
        defaults = ap_sticks.CopterSticks()
        for axis, number in zip(ap_sticks.AXES, range(1, 5)):
            channel = getattr(defaults, axis)
            writable[ap_sticks.RCMAP[axis]] = (number, True)
            writable.update({f"RC{number}_MIN": (channel.min, True), f"RC{number}_MAX": (channel.max, True),
                             f"RC{number}_TRIM": (channel.trim, True), f"RC{number}_DZ": (channel.dead_zone, True),
                             f"RC{number}_REVERSED": (int(channel.reversed), True)})
        writable.update({
            "PILOT_Y_EXPO": (defaults.yaw_expo, False),
            "THR_DZ": (defaults.throttle_deadzone, True),
            "PILOT_SPEED_UP": (defaults.climb_max * 100.0, False),  # cm/s
            "PILOT_SPEED_DN": (0.0, False),  # cm/s; 0: PILOT_SPEED_UP
            "SYSID_MYGCS": (255, True),  # the ground station whose sticks are heard
            "RC_OVERRIDE_TIME": (3.0, False),  # s an override lasts
            "RC_FS_TIMEOUT": (1.0, False),  # s without RC before the radio failsafe
            "FS_THR_ENABLE": (1, True),  # radio failsafe action: 0 none, 1 RTL, 3 LAND
            "FS_THR_VALUE": (975, True),  # throttle PWM below which the radio has failed
        })
        table.update({name: _Param(float(v), is_int, False) for name, (v, is_int) in read_only.items()})
        table.update({name: _Param(float(v), is_int, True) for name, (v, is_int) in writable.items()})
        return table

    def _manual_params(self):
        """The PX4 flavour's manual parameters, and ArduCopter's sticks; ValueError when they cannot be flown."""
        values = {name: param.value for name, param in self.params_table.items()}
        self.copter_sticks = ap_sticks.CopterSticks.from_params(values)
        if int(values["FS_THR_ENABLE"]) not in RADIO_FAILSAFE_ACTIONS or values["RC_FS_TIMEOUT"] <= 0.0:
            raise ValueError(f"need FS_THR_ENABLE in {sorted(RADIO_FAILSAFE_ACTIONS)} and RC_FS_TIMEOUT > 0")
        if values["RC_OVERRIDE_TIME"] <= 0.0:
            raise ValueError("RC_OVERRIDE_TIME must be > 0 (overrides that never last)")
        return super()._manual_params()

    def _learn_params(self) -> None:
        for name in self.model.param_names:
            self._reads.values[name] = self.params_table[name].value

    @staticmethod
    def _wire_value(param: _Param) -> tuple[float, int]:
        """ArduPilot's encoding: an integer's value is the float itself."""
        return param.value, mavlink.MAV_PARAM_TYPE_INT32 if param.is_int else mavlink.MAV_PARAM_TYPE_REAL32

    @staticmethod
    def _value_of(param: _Param, wire: float) -> float:
        return float(round(wire)) if param.is_int and math.isfinite(wire) else wire

    def _set_param(self, name: str, param: _Param, value: float) -> None:
        super()._set_param(name, param, value)
        self._learn_params()

    # -- modes ------------------------------------------------------------------------------
    def _heartbeat(self):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode in _POSITION_CONTROLLED or (self.mode is FlightMode.OFFBOARD and self._angle is None):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return self._mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode_number, state)

    def _set_mode(self, mode: FlightMode, reason: str) -> None:
        number = self._next_number if self._next_number is not None else _NUMBER[mode]
        self._next_number = None
        if mode is FlightMode.OFFBOARD and (self.mode is not FlightMode.OFFBOARD or number != self.mode_number):
            self._angle, self._timed_out = None, False  # GUIDED starts by holding where it is
        changed = number != self.mode_number
        self.mode_number = number
        if changed and mode is self.mode:  # GUIDED <-> GUIDED_NOGPS: one control law, two numbers
            self._send(self._heartbeat())
        super()._set_mode(mode, reason)

    def _cmd_set_mode(self, params) -> int:
        base, number = self._finite(params, 1, 2)
        if not int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or int(number) not in _FLOWN_AS:
            raise _Rejected(mavlink.MAV_RESULT_DENIED, f"mode {ARDUCOPTER_MODES.get(int(number), int(number))} "
                            "not supported")
        mode = _FLOWN_AS[int(number)]
        if mode.is_manual and not self._manual_control_live():
            raise _Rejected(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, f"{ARDUCOPTER_MODES[int(number)]}: no RC")
        self._next_number = int(number)
        self._set_mode(mode, "external command")
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, msg, now, link) -> None:
        """SET_MODE: custom_mode is the ArduCopter mode number."""
        if msg.target_system != self.system_id:
            self.counters["not_for_us"] += 1
            return
        try:
            self._cmd_set_mode([msg.base_mode, msg.custom_mode])
        except _Rejected as rejected:
            self._announce(CommandRejected(mavlink.MAV_CMD_DO_SET_MODE, rejected.result, rejected.reason), rejected.reason)

    # -- attitude targets ---------------------------------------------------------------------
    def _on_set_attitude_target(self, msg, now, link) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        if self.mode is not FlightMode.OFFBOARD or self.mode_number not in ARDUCOPTER_GUIDED:
            return self._drop("not_guided")  # ArduCopter: not in a guided mode, ignored
        fields = [*msg.q, msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust]
        if not all(math.isfinite(v) for v in fields):
            return self._drop("non_finite_setpoint")
        if abs(math.sqrt(sum(c * c for c in msg.q)) - 1.0) > 1e-3:
            return self._drop("quaternion_norm")
        u = self.model.decode(parse_frame(msg.pack(self._mav)), None)
        if u is None:
            return self._drop("mask_refused")
        roll, pitch, feed_forward, vertical = u  # decoded with no heading: the yaw entry is the feed-forward
        roll, pitch = self._lean_limited(roll, pitch)
        yaw_sp = euler_from_quaternion(msg.q)[2]
        self._angle = (roll, pitch, yaw_sp, feed_forward, vertical, self.model.vertical == "thrust")
        self.climb_demand = None if self._angle[5] else vertical
        self._setpoint_time, self._timed_out = now, False
        self.setpoints_accepted += 1

    def _lean_limited(self, roll: float, pitch: float) -> tuple[float, float]:
        """Roll and pitch scaled together so their norm is within ANGLE_MAX (ArduCopter's lean limit)."""
        limit = math.radians(self.params_table["ANGLE_MAX"].value / 100.0)
        total = math.hypot(roll, pitch)
        return (roll, pitch) if total <= limit else (roll * limit / total, pitch * limit / total)

    def _check_offboard_stream(self) -> None:
        """GUID_TIMEOUT without a target: level, hold the altitude, stay in GUIDED (and say so once)."""
        if self.mode is not FlightMode.OFFBOARD or self._angle is None or self._timed_out:
            return
        timeout = self.params_table["GUID_TIMEOUT"].value
        if self.time - self._setpoint_time > timeout:
            self._timed_out = True
            self._angle = (0.0, 0.0, float(self.x[8]), 0.0, 0.0, False)
            self.climb_demand = 0.0
            self._send(self._mav.statustext_encode(mavlink.MAV_SEVERITY_WARNING,
                                                   f"GUIDED: no target for {timeout:g} s, levelling".encode()))

    # -- sticks --------------------------------------------------------------------------------
    def _from_my_gcs(self, msg) -> bool:
        """ArduCopter hears sticks only from its ground station (``SYSID_MYGCS``)."""
        if msg.get_srcSystem() != int(self.params_table["SYSID_MYGCS"].value):
            self.counters["not_my_gcs"] += 1
            return False
        return True

    def _on_manual_control(self, msg, now, link) -> None:
        """MANUAL_CONTROL as RC overrides (``manual_override``): for this system only, z >= 0."""
        if not self._from_my_gcs(msg):
            return
        if msg.target != self.system_id:
            self.counters["not_for_us"] += 1
            return
        if msg.z < 0:
            return self._drop("negative_throttle")  # "Copter doesn't do negative thrust"
        axes = {"roll": msg.y, "pitch": msg.x, "throttle": msg.z, "yaw": msg.r}
        for axis, channel in zip(ap_sticks.AXES, self.copter_sticks.channels):
            self._overrides[channel.number] = (ap_sticks.pwm_of_axis(axes[axis], channel, axis), now)
        self._took_sticks(now)

    def _on_rc_channels_override(self, msg, now, link) -> None:
        """RC_CHANNELS_OVERRIDE: each channel's PWM, or the spec's "ignore" and "release"."""
        if not self._from_my_gcs(msg):
            return
        for number in range(1, 19):
            value = channel_value(getattr(msg, f"chan{number}_raw"), number)
            if value != IGNORE:
                self._overrides[number] = (0 if value == RELEASE else value, now)
        self._took_sticks(now)

    def _took_sticks(self, now: float) -> None:
        self._sticks_time = now
        pwm = self.stick_pwm()
        if pwm is not None:  # the PX4 reading of the same sticks, for POSHOLD
            s = self.copter_sticks
            self.sticks = Sticks(roll=ap_sticks.norm_in(pwm.roll, s.roll), pitch=-ap_sticks.norm_in(pwm.pitch, s.pitch),
                                 yaw=ap_sticks.norm_in(pwm.yaw, s.yaw),
                                 throttle=ap_sticks.range_in(pwm.throttle, s.throttle) / 500.0 - 1.0)
        if self.mode.is_manual:
            self.setpoints_accepted += 1

    def stick_pwm(self) -> ap_sticks.Pwm | None:
        """The four sticks' PWM as the vehicle flies them now (None: a stick channel has no live override)."""
        timeout = self.params_table["RC_OVERRIDE_TIME"].value
        pwm = []
        for channel in self.copter_sticks.channels:
            value, at = self._overrides.get(channel.number, (0, -math.inf))
            if value == 0 or self.time - at > timeout:
                return None
            pwm.append(value)
        return ap_sticks.Pwm(*pwm)

    def _manual_control_live(self) -> bool:
        """RC is there: every stick channel overridden, the last stick frame within RC_FS_TIMEOUT."""
        recent = self.time - self._sticks_time <= self.params_table["RC_FS_TIMEOUT"].value
        return recent and self.stick_pwm() is not None

    def _throttle_failed(self) -> bool:
        pwm = self.stick_pwm()
        return pwm is not None and pwm.throttle < self.params_table["FS_THR_VALUE"].value

    def _check_manual_control(self) -> None:
        """The radio failsafe in STABILIZE/ALT_HOLD: FS_THR_ENABLE's action; on the ground, disarm."""
        if not (self.armed and self.mode.is_manual) or (self._manual_control_live() and not self._throttle_failed()):
            return
        action = RADIO_FAILSAFE_ACTIONS[int(self.params_table["FS_THR_ENABLE"].value)]
        reason = "failsafe: radio"
        if self.landed and not self._airborne:
            self._set_armed(False, reason)
        elif action is not None:
            self._set_mode(action, reason)

    def _check_manual_arming(self) -> None:
        """ArduCopter's RC arming checks: RC present, throttle not below FS_THR_VALUE, not too high for the mode."""
        if not self._manual_control_live():
            raise _Rejected(mavlink.MAV_RESULT_DENIED, "Arm: no RC")
        if self._throttle_failed():
            raise _Rejected(mavlink.MAV_RESULT_DENIED, "Arm: Throttle below failsafe")
        pwm, s = self.stick_pwm(), self.copter_sticks
        climb = ap_sticks.decode_althold(pwm, s).last
        if climb > 0.0 or (self.mode_number == 0 and ap_sticks.range_in(pwm.throttle, s.throttle) > 0):
            raise _Rejected(mavlink.MAV_RESULT_DENIED, "Arm: Throttle too high")

    def _fly_sticks(self) -> np.ndarray:
        """STABILIZE and ALT_HOLD from the sticks' PWM (no live sticks: level, and no climb)."""
        s, p = self.copter_sticks, self.params
        pwm = self.stick_pwm() or ap_sticks.Pwm(s.roll.trim, s.pitch.trim, s.throttle.min, s.yaw.trim)
        if self.mode_number == 0:
            self.climb_demand = None
            roll, pitch, yaw_rate, thrust = ap_sticks.decode_stabilize(pwm, s)
            if self.landed and ap_sticks.range_in(pwm.throttle, s.throttle) == 0:
                return np.zeros(4)  # throttle zero on the ground: the motors idle
            return np.array([roll, pitch, yaw_rate, thrust * p.max_thrust])
        roll, pitch, yaw_rate, climb = ap_sticks.decode_althold(pwm, s)
        self.climb_demand = climb
        return self._manual.hold_altitude(roll, pitch, yaw_rate, climb, (0.0, p.max_thrust), self.x, self.landed, p)

    def _control(self) -> np.ndarray:
        if self.armed and self.mode.is_manual and self.mode_number in ARDUCOPTER_STICK_MODES:
            return self._fly_sticks()
        if not (self.armed and self.mode is FlightMode.OFFBOARD):
            return super()._control()
        if self._angle is None:  # GUIDED before any target: hold position
            if self.landed and not self._airborne:
                return np.zeros(4)
            roll, pitch, thrust = track_velocity(hold_velocity(self._target, self.x[:3]), self.x, self.params)
            return np.array([roll, pitch, 4.5 * wrap_angle(self._target_yaw - self.x[8]), thrust])
        roll, pitch, yaw_sp, feed_forward, vertical, use_thrust = self._angle
        if self.landed and vertical <= 0.0:
            return np.zeros(4)  # land complete and no climb asked: the motors idle
        yaw_rate = feed_forward + self.params_table["ATC_ANG_YAW_P"].value * wrap_angle(yaw_sp - self.x[8])
        lift = max(math.cos(roll) * math.cos(pitch), 0.1)
        p = self.params
        if use_thrust:
            thrust = vertical
        else:
            up, down = self.model.climb_limits
            climb = min(max(vertical, -down), up)
            thrust = p.mass * (p.gravity + VEL_GAIN * (climb + self.x[5])) / lift
        return np.array([roll, pitch, yaw_rate, min(max(thrust, 0.0), p.max_thrust)])

    def _attitude_target(self):
        if self.mode is not FlightMode.OFFBOARD or self._angle is None:
            return super()._attitude_target()
        roll, pitch, yaw_rate, thrust = self.u
        q = quaternion_from_euler(roll, pitch, self._angle[2])
        return self._mav.attitude_target_encode(self._boot_ms, 0, q, 0.0, 0.0, yaw_rate, thrust / self.params.max_thrust)

    _handlers.update({"SET_ATTITUDE_TARGET": _on_set_attitude_target, "SET_MODE": _on_set_mode,
                      "MANUAL_CONTROL": _on_manual_control, "RC_CHANNELS_OVERRIDE": _on_rc_channels_override})
