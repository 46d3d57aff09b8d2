"""The built-in vehicle as an ArduCopter, sans-IO: the same dynamics and links, ArduPilot's wire and semantics.

``ArduCopter`` is ``sim.vehicle.Vehicle`` with what ArduPilot does differently, in outline
(``copilot sim --autopilot ardupilot``, ``copilot demo --autopilot ardupilot``):

* HEARTBEAT: ``MAV_AUTOPILOT_ARDUPILOTMEGA``, quadrotor, ``custom_mode`` the ArduCopter mode
  number (``ARDUCOPTER_MODES``), base_mode CUSTOM_MODE | STABILIZE | MANUAL_INPUT (always, as
  ArduCopter sets it), GUIDED where a position controller flies, ARMED. MAVProxy and MAVSDK
  take it for an ArduCopter and name its modes.
* Modes: STABILIZE (0), ALT_HOLD (2), GUIDED (4), LOITER (5), RTL (6), LAND (9), POSHOLD (16)
  and GUIDED_NOGPS (20), set by ``MAV_CMD_DO_SET_MODE`` (param 2 the mode number) or SET_MODE.
  They fly the PX4 flavour's control laws of the same kind (STABILIZE as STABILIZED, ALT_HOLD
  as ALTCTL, LOITER as HOLD, POSHOLD as POSCTL); the manual ones need a live MANUAL_CONTROL
  stream, as ArduCopter needs RC. GUIDED needs no setpoint stream to enter: it holds position.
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
  ``ATC_ANGLE_BOOST``, ``ATC_ANG_YAW_P`` beside the PX4 flavour's, integers sent as plain floats
  (ArduPilot's encoding, not PX4's bytewise one).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from copilot.mavlink.framing import parse_frame
from copilot.mavlink.params import VehicleParams
from copilot.mavlink.vehicle_model import ARDUCOPTER_GUIDED, ARDUCOPTER_MODES, Limits, VehicleModel
from copilot.rotations import euler_from_quaternion, quaternion_from_euler, wrap_angle
from sim.control import VEL_GAIN, hold_velocity, track_velocity
from sim.vehicle import CommandRejected, FlightMode, Vehicle, _Param, _Rejected

__all__ = ["ArduCopter", "ARDUCOPTER_MODES"]

_FLOWN_AS = {0: FlightMode.STABILIZED, 2: FlightMode.ALTCTL, 4: FlightMode.OFFBOARD, 5: FlightMode.HOLD,
             6: FlightMode.RETURN, 9: FlightMode.LAND, 16: FlightMode.POSCTL, 20: FlightMode.OFFBOARD}
_NUMBER = {FlightMode.STABILIZED: 0, FlightMode.MANUAL: 0, FlightMode.ALTCTL: 2, FlightMode.OFFBOARD: 4,
           FlightMode.TAKEOFF: 4, FlightMode.HOLD: 5, FlightMode.RETURN: 6, FlightMode.LAND: 9, FlightMode.POSCTL: 16}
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
        table.update({name: _Param(float(v), is_int, False) for name, (v, is_int) in read_only.items()})
        table.update({name: _Param(float(v), is_int, True) for name, (v, is_int) in writable.items()})
        return table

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

    def _control(self) -> np.ndarray:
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

    _handlers.update({"SET_ATTITUDE_TARGET": _on_set_attitude_target, "SET_MODE": _on_set_mode})
