"""A PX4-flavoured MAVLink autopilot around the dynamics, sans-IO.

``Vehicle`` is a state machine: MAVLink bytes and the simulated time go in, MAVLink
frames and past-tense events come out. It never touches a socket or a clock, so the
endpoint (``sim.endpoint``) decides whether time is real, sped up or locked to the
pilot, and tests drive it frame by frame::

    vehicle = Vehicle()
    vehicle.receive(frame_bytes, now=0.0)   # commands, setpoints, params, pings
    vehicle.advance(now=0.1)                # five 50 Hz ticks of the dynamics + telemetry
    vehicle.frames_to_send()                # bytes for every link
    vehicle.events_to_handle()              # ModeChanged, CommandRejected, InputDropped, ...

It speaks enough PX4 that QGroundControl, MAVProxy and MAVSDK treat it as one:

* HEARTBEAT (quadrotor, MAV_AUTOPILOT_PX4) with base_mode bit 128 when armed and
  ``custom_mode = main << 16 | sub << 24`` (CUSTOM_MODE_ENABLED set); SYS_STATUS whose
  gyro/accel/mag/GPS health bits and HOME_POSITION make MAVSDK call it armable; 50 Hz
  ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED; GLOBAL_POSITION_INT and GPS_RAW_INT
  from a fixed home (flat-earth NED -> geodetic); EXTENDED_SYS_STATE (landed state);
  ATTITUDE_TARGET, the echo of what the attitude loop is given. SET_MESSAGE_INTERVAL and
  REQUEST_MESSAGE change or fetch any of them; AUTOPILOT_VERSION and PROTOCOL_VERSION (MAVLink
  2.0) come on request only. A message it does not have (COMPONENT_METADATA,
  COMPONENT_INFORMATION, AVAILABLE_MODES: QGroundControl asks on connect) is DENIED at once, as
  PX4 does, so a ground station moves on instead of waiting.
* The QGroundControl connect sequence, answered as PX4 answers it: AUTOPILOT_VERSION,
  PROTOCOL_VERSION (also MAV_CMD_REQUEST_PROTOCOL_VERSION), the parameters, and the mission,
  fence and rally lists, which it keeps: any component can upload and download them with the
  MAVLink mission protocol (``sim.missions``); it flies no AUTO.MISSION.
* Modes: OFFBOARD, HOLD (AUTO.LOITER), TAKEOFF, LAND, RETURN (AUTO.RTL: home at the altitude
  it flies, then LAND), and PX4's manual modes MANUAL, STABILIZED, ALTCTL and POSCTL, flown from
  MANUAL_CONTROL with PX4's stick semantics (``copilot.mavlink.sticks``, control laws in
  ``sim.control``). A manual mode can be entered only while a MANUAL_CONTROL stream is live;
  arming in one needs it too, and the throttle low (MANUAL/STABILIZED, PX4's "high throttle"
  check) or not above centre (ALTCTL/POSCTL), unless forced. When the sticks stop for
  ``COM_RC_LOSS_T`` while armed in a manual mode, ``NAV_RCL_ACT`` is flown (1 HOLD, 2 RETURN,
  3 LAND; on the ground it disarms) with a STATUSTEXT. HEARTBEAT base_mode carries PX4's flags
  per mode (MANUAL_INPUT_ENABLED in the manual modes). Every COMMAND_LONG/COMMAND_INT
  addressed to it gets a COMMAND_ACK (unknown ones MAV_RESULT_UNSUPPORTED).
* SET_ATTITUDE_TARGET, per its type_mask, becomes ``u = [roll, pitch, yaw_rate, T]``:
  the quaternion gives roll and pitch; ``body_yaw_rate`` gives the yaw rate, and the
  quaternion's yaw is then ignored; only when the yaw-rate bit says "ignore" is the
  heading steered to the quaternion's yaw (a P loop, as PX4 does for MAVSDK's
  ``set_attitude``). Thrust 0..1 maps to ``T = thrust * max_thrust``. Body roll/pitch
  rate setpoints (attitude ignored) are refused: the inner loop is angle-commanded.
  Setpoints steer the vehicle only in OFFBOARD, which, as in PX4, can be entered only
  while a setpoint stream is live; when the stream stops for ``COM_OF_LOSS_T`` (0.5 s)
  the vehicle fails over to HOLD (or LAND, ``COM_OBL_RC_ACT`` = 4) and says so in the
  mode and a STATUSTEXT.

Bad input never reaches the dynamics and never raises: a frame with a bad CRC, a
setpoint or command with NaN/inf in a field it uses (fields MAVLink leaves optional may
be NaN, as MAVSDK sends them), or a zero quaternion is refused, counted in ``counters``
and reported as an event (and, for commands, in the ACK).
"""

from __future__ import annotations

import enum
import math
import struct
from collections import Counter
from dataclasses import dataclass
from typing import Hashable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from copilot.mavlink.attitude import YAW_P_GAIN  # the heading loop the proxy's decoding models
from copilot.mavlink.extra_messages import MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message
from copilot.mavlink.sticks import PARAM_NAMES as STICK_PARAMS
from copilot.mavlink.sticks import StickParams, Sticks, axes_in_range, sticks_from_axes
from copilot.rotations import euler_from_quaternion, quaternion_from_euler, wrap_angle
from sim.control import ManualController, PositionLimits, hold_velocity, track_velocity
from sim.dynamics import DT, MultirotorParams, hover_state, is_landed, step
from sim.missions import MISSION_MESSAGES, MissionStore

__all__ = [
    "ArmingChanged",
    "CommandRejected",
    "FlightMode",
    "Home",
    "InputDropped",
    "ModeChanged",
    "PeerSeen",
    "Vehicle",
]

EARTH_RADIUS = 6378137.0  # m, WGS-84 equatorial radius for the flat-earth conversion
PX4_VERSION = (1, 15, 0)  # reported in AUTOPILOT_VERSION, the PX4 release the behaviour follows
FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2 that forces (dis)arming, as in PX4

RETURN_RADIUS = 0.5  # m from home where RETURN starts to land
THROTTLE_LOW, THROTTLE_ABOVE_CENTRE = -0.8, 0.2  # PX4's arming limits on the throttle stick (-1..1)

_MOVING = [2, 3, 4, 5, 6, 7, 9, 10, 11]  # state entries that are all 0 when resting on the ground, level

# SET_ATTITUDE_TARGET type_mask bits.
IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE = 1, 2, 4
IGNORE_THRUST, IGNORE_ATTITUDE = 64, 128

SENSORS = (  # what SYS_STATUS reports present, enabled and healthy
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)


class FlightMode(enum.Enum):
    """The PX4 modes the vehicle flies, valued (main mode, sub mode)."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    TAKEOFF = (4, 2)  # AUTO.TAKEOFF
    HOLD = (4, 3)  # AUTO.LOITER
    RETURN = (4, 5)  # AUTO.RTL
    LAND = (4, 6)  # AUTO.LAND
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return main << 16 | sub << 24

    @property
    def is_manual(self) -> bool:
        """Flown from MANUAL_CONTROL (PX4: needs manual control to enter, arm and stay in)."""
        return bool(_BASE_MODE[self] & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)


# HEARTBEAT base_mode flags per mode beside CUSTOM_MODE_ENABLED and SAFETY_ARMED, as PX4's
# get_mavlink_navigation_mode sets them for a multicopter (OFFBOARD as this simulator always sent it).
_MANUAL_FLAGS = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_AUTO_FLAGS = (
    mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
)
_BASE_MODE = {
    FlightMode.MANUAL: _MANUAL_FLAGS,
    FlightMode.STABILIZED: _MANUAL_FLAGS,
    FlightMode.ALTCTL: _MANUAL_FLAGS,
    FlightMode.POSCTL: _MANUAL_FLAGS | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED,
    FlightMode.TAKEOFF: _AUTO_FLAGS,
    FlightMode.HOLD: _AUTO_FLAGS,
    FlightMode.RETURN: _AUTO_FLAGS,
    FlightMode.LAND: _AUTO_FLAGS,
    FlightMode.OFFBOARD: mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED,
}

RC_LOSS_ACTIONS = {1: FlightMode.HOLD, 2: FlightMode.RETURN, 3: FlightMode.LAND}  # NAV_RCL_ACT values flown


@dataclass(frozen=True)
class Home:
    """The geodetic origin of the local NED frame (default: PX4 SITL's field in Zurich)."""

    lat: float = 47.397742  # deg
    lon: float = 8.545594  # deg
    alt: float = 488.0  # m above mean sea level

    def geodetic(self, north: float, east: float, down: float) -> tuple[float, float, float]:
        """Flat-earth NED (m) -> (lat deg, lon deg, alt m); fine over a training field."""
        lat = self.lat + math.degrees(north / EARTH_RADIUS)
        lon = self.lon + math.degrees(east / (EARTH_RADIUS * math.cos(math.radians(self.lat))))
        return lat, lon, self.alt - down


# Events, past tense: what happened, for the endpoint to log.


@dataclass(frozen=True)
class ModeChanged:
    mode: FlightMode
    reason: str


@dataclass(frozen=True)
class ArmingChanged:
    armed: bool
    reason: str


@dataclass(frozen=True)
class CommandRejected:
    command: int  # MAV_CMD
    result: int  # MAV_RESULT sent in the ACK
    reason: str


@dataclass(frozen=True)
class InputDropped:
    """A frame or setpoint was refused; ``counters[reason]`` counts them."""

    reason: str


@dataclass(frozen=True)
class PeerSeen:
    """First HEARTBEAT from another MAVLink system/component."""

    system: int
    component: int
    link: Hashable


@dataclass(frozen=True)
class _Setpoint:
    """The pilot's latest attitude setpoint; ``yaw`` is set only when heading is steered."""

    roll: float = 0.0  # rad
    pitch: float = 0.0  # rad
    yaw_rate: float = 0.0  # rad/s, used when yaw is None
    yaw: float | None = None  # rad, heading target from the quaternion
    thrust: float = 0.0  # N


class _Rejected(Exception):
    """Raised inside a command handler; becomes the ACK result and a CommandRejected.

    ``quiet``: no STATUSTEXT either, for refusals a ground station expects (PX4 sends none when
    QGroundControl probes for COMPONENT_METADATA on every connect).
    """

    def __init__(self, result: int, reason: str, quiet: bool = False):
        super().__init__(reason)
        self.result, self.reason, self.quiet = result, reason, quiet


@dataclass
class _Param:
    value: float
    is_int: bool
    writable: bool


class Vehicle:
    """One simulated PX4 multirotor; see the module docstring for what it speaks.

    ``now`` everywhere is simulated seconds since boot; the dynamics advance in whole
    ``DT`` ticks, and ``time`` is the time of the last tick.
    """

    def __init__(
        self,
        params: MultirotorParams = MultirotorParams(),
        *,
        system_id: int = 1,
        component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
        home: Home = Home(),
    ):
        if not 1 <= system_id <= 255:
            raise ValueError(f"system_id must be 1..255, got {system_id}")
        self.params, self.system_id, self.component_id, self.home = params, system_id, component_id, home
        self.x = hover_state(1)[0]
        self.landed = True  # on the ground at rest (``is_landed``), updated every tick
        self.u = np.zeros(4)  # the control the last tick flew
        self.time = 0.0
        self.armed = False
        self.mode = FlightMode.HOLD
        self.counters: Counter[str] = Counter()  # refused input, by reason
        # Pilot commands taken: SET_ATTITUDE_TARGETs, and MANUAL_CONTROLs while a manual mode flies them
        # (a lockstep clock ticks once per command).
        self.setpoints_accepted = 0
        self._mav = mavlink.MAVLink(None, system_id, component_id)
        self._parsers: dict[Hashable, mavlink.MAVLink] = {}
        self._peers: set[tuple[int, int]] = set()
        self._frames: list[bytes] = []
        self._events: list = []
        self._setpoint = _Setpoint()
        self._setpoint_time = -math.inf
        self.sticks = Sticks()  # the latest MANUAL_CONTROL, invalid axes filled from the one before
        self._sticks_time = -math.inf
        self._manual = ManualController()
        self._target = self.x[:3].copy()  # position the autopilot holds or flies to
        self._target_yaw = 0.0
        self._airborne = False  # left the ground since arming
        self._landed_since: float | None = 0.0
        self.params_table = self._make_params()
        self._stick_params, self._position_limits = self._manual_params()
        self._builders = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            MAVLINK_MSG_ID_PROTOCOL_VERSION: self._protocol_version,
        }
        # Default stream intervals, s (0: only on request).
        self.default_intervals = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: DT,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: DT,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: DT,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0.1,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.2,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: 0.0,
            MAVLINK_MSG_ID_PROTOCOL_VERSION: 0.0,
        }
        self.intervals = dict(self.default_intervals)
        self._next_due = {msg_id: 0.0 for msg_id in self.intervals}
        self._commands = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mavlink.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_autopilot_version,
            mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: self._cmd_request_protocol_version,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home_position,
        }
        self._after_ack: list[int] = []  # messages a command asked for, sent after its ACK
        self.missions = MissionStore(self._mav, self.counters)

    # ------------------------------------------------------------------ public API

    def receive(self, data: bytes, now: float, link: Hashable = 0) -> None:
        """Handle bytes that arrived on ``link`` (a TCP stream may split frames: one parser per link)."""
        parser = self._parsers.get(link)
        if parser is None:
            parser = self._parsers[link] = mavlink.MAVLink(None)
            parser.robust_parsing = True
        for msg in parser.parse_buffer(data) or ():
            if isinstance(msg, mavlink.MAVLink_bad_data):
                self._drop("bad_frame")
                continue
            handler = self._handlers.get(msg.get_type())
            if handler is not None:
                handler(self, msg, now, link)

    def close_link(self, link: Hashable) -> None:
        """Forget a link's parser (a TCP client went away)."""
        self._parsers.pop(link, None)

    def advance(self, now: float) -> int:
        """Run every whole tick up to ``now``, emitting due telemetry; returns the ticks run."""
        ticks = 0
        while self.time + DT <= now + 1e-9:
            self._tick()
            ticks += 1
        return ticks

    def frames_to_send(self) -> list[bytes]:
        frames, self._frames = self._frames, []
        return frames

    def events_to_handle(self) -> list:
        events, self._events = self._events, []
        return events

    # ------------------------------------------------------------------ the tick

    def _tick(self) -> None:
        self._check_offboard_stream()
        self._check_manual_control()
        self.u = self._control()
        if self.armed or self.x[_MOVING].any():  # at rest with motors off nothing can change
            self.x = step(self.x[None], self.u[None], DT, self.params)[0]
            self.landed = bool(is_landed(self.x[None])[0])
        self.time = round(self.time + DT, 9)
        self._update_landing()
        for msg in self.missions.handle_timer(self.time):
            self._send(msg)
        for msg_id, interval in self.intervals.items():
            if interval > 0 and self._next_due[msg_id] <= self.time + 1e-9:
                self._send(self._builders[msg_id]())
                self._next_due[msg_id] = max(self._next_due[msg_id] + interval, self.time + 0.5 * DT)

    def _param(self, name: str) -> float:
        return self.params_table[name].value

    def _check_offboard_stream(self) -> None:
        if self.mode is not FlightMode.OFFBOARD:
            return
        if self.time - self._setpoint_time > self._param("COM_OF_LOSS_T"):
            fallback = FlightMode.LAND if self._param("COM_OBL_RC_ACT") == 4 else FlightMode.HOLD
            self._set_mode(fallback, f"failsafe: no offboard setpoint for {self._param('COM_OF_LOSS_T'):g} s")

    def _manual_control_live(self) -> bool:
        return self.time - self._sticks_time <= self._param("COM_RC_LOSS_T")

    def _check_manual_control(self) -> None:
        """Manual-control loss in a manual mode: PX4's NAV_RCL_ACT (on the ground: disarm)."""
        if not (self.armed and self.mode.is_manual) or self._manual_control_live():
            return
        reason = f"failsafe: no manual control for {self._param('COM_RC_LOSS_T'):g} s"
        if self.landed and not self._airborne:
            self._set_armed(False, reason)
        else:
            self._set_mode(RC_LOSS_ACTIONS[int(self._param("NAV_RCL_ACT"))], reason)

    def _control(self) -> np.ndarray:
        if not self.armed:
            return np.zeros(4)
        yaw = self.x[8]
        if self.mode is FlightMode.OFFBOARD:
            sp = self._setpoint
            yaw_rate = sp.yaw_rate if sp.yaw is None else YAW_P_GAIN * wrap_angle(sp.yaw - yaw)
            return np.array([sp.roll, sp.pitch, yaw_rate, sp.thrust])
        if self.mode in (FlightMode.MANUAL, FlightMode.STABILIZED):
            return self._manual.stabilized(self.sticks, self._stick_params, self.landed, self.params)
        if self.mode is FlightMode.ALTCTL:
            return self._manual.altitude(
                self.sticks, self._stick_params, self._position_limits, self.x, self.landed, self.params)
        if self.mode is FlightMode.POSCTL:
            return self._manual.position(
                self.sticks, self._stick_params, self._position_limits, self.x, self.landed, self.params)
        if self.mode is FlightMode.HOLD and self.landed and not self._airborne:
            return np.zeros(4)  # armed on the ground in HOLD: motors idle
        v_ref = hold_velocity(self._target, self.x[:3])
        if self.mode is FlightMode.LAND:
            v_ref[2] = self._param("MPC_LAND_SPEED")
        else:
            climb = self._param("MPC_TKO_SPEED")
            v_ref[2] = np.clip(v_ref[2], -climb, climb)
        roll, pitch, thrust = track_velocity(v_ref, self.x, self.params)
        return np.array([roll, pitch, YAW_P_GAIN * wrap_angle(self._target_yaw - yaw), thrust])

    def _update_landing(self) -> None:
        if not self.landed:
            self._landed_since = None
            self._airborne |= self.armed
        elif self._landed_since is None:
            self._landed_since = self.time
        if self.mode is FlightMode.TAKEOFF and self.x[2] <= self._target[2] + 0.1:
            self._set_mode(FlightMode.HOLD, "takeoff altitude reached")
        if self.mode is FlightMode.RETURN and math.hypot(*self.x[:2]) <= RETURN_RADIUS:
            self._set_mode(FlightMode.LAND, "home reached")
        landed_for = self.time - self._landed_since if self._landed_since is not None else 0.0
        if self.armed and self._airborne and landed_for >= self._param("COM_DISARM_LAND"):
            self._set_armed(False, "landed")

    # ------------------------------------------------------------------ state changes

    def _set_mode(self, mode: FlightMode, reason: str) -> None:
        if mode is not FlightMode.OFFBOARD:
            self._target, self._target_yaw = self.x[:3].copy(), float(self.x[8])
        if mode is FlightMode.RETURN:  # home at the altitude it flies at
            self._target[:2] = 0.0
        if mode is self.mode:
            return
        self._manual.reset()
        self.mode = mode
        self._send(self._heartbeat())  # tell GCSs now rather than at the next 1 Hz beat
        self._announce(ModeChanged(mode, reason), f"{mode.name}: {reason}", failsafe=reason.startswith("failsafe"))

    def _set_armed(self, armed: bool, reason: str) -> None:
        if armed == self.armed:
            return
        self.armed, self._airborne = armed, False
        if not armed and self.mode is not FlightMode.OFFBOARD and not self.mode.is_manual:
            self._set_mode(FlightMode.HOLD, "disarmed")
        self._send(self._heartbeat())
        self._announce(ArmingChanged(armed, reason), f"{'Armed' if armed else 'Disarmed'}: {reason}")

    def _announce(self, event, text: str, failsafe: bool = False) -> None:
        self._events.append(event)
        warn = failsafe or isinstance(event, CommandRejected)
        severity = mavlink.MAV_SEVERITY_WARNING if warn else mavlink.MAV_SEVERITY_INFO
        self._send(self._mav.statustext_encode(severity, text[:50].encode()))

    def _drop(self, reason: str) -> None:
        self.counters[reason] += 1
        self._events.append(InputDropped(reason))

    def _send(self, msg) -> None:
        self._frames.append(msg.pack(self._mav))

    # ------------------------------------------------------------------ handlers

    def _for_me(self, system: int, component: int) -> bool:
        if system in (0, self.system_id) and component in (0, self.component_id):
            return True
        self.counters["not_for_us"] += 1
        return False

    def _on_heartbeat(self, msg, now, link) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if peer not in self._peers:
            self._peers.add(peer)
            self._events.append(PeerSeen(*peer, link))

    def _on_set_attitude_target(self, msg, now, link) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        mask, previous = msg.type_mask, self._setpoint
        use_attitude = not mask & IGNORE_ATTITUDE
        use_yaw_rate = not mask & IGNORE_YAW_RATE
        use_thrust = not mask & IGNORE_THRUST
        used = (list(msg.q) if use_attitude else []) + [msg.body_yaw_rate] * use_yaw_rate + [msg.thrust] * use_thrust
        if not all(math.isfinite(v) for v in used):  # only the fields the mask uses
            return self._drop("non_finite_setpoint")
        if not use_attitude and not (mask & IGNORE_ROLL_RATE and mask & IGNORE_PITCH_RATE):
            return self._drop("rate_setpoint_unsupported")
        roll, pitch, yaw = previous.roll, previous.pitch, previous.yaw
        if use_attitude:
            norm = math.sqrt(sum(c * c for c in msg.q))
            if norm < 1e-6:
                return self._drop("zero_quaternion")
            roll, pitch, yaw = euler_from_quaternion([c / norm for c in msg.q])
        if use_yaw_rate:
            yaw = None
        thrust = min(max(msg.thrust, 0.0), 1.0) * self.params.max_thrust if use_thrust else previous.thrust
        self._setpoint = _Setpoint(roll, pitch, msg.body_yaw_rate if use_yaw_rate else previous.yaw_rate, yaw, thrust)
        self._setpoint_time = now
        self.setpoints_accepted += 1

    def _on_set_mode(self, msg, now, link) -> None:
        """SET_MODE, the message older GCSs send instead of DO_SET_MODE; no ACK exists for it."""
        if msg.target_system != self.system_id:
            self.counters["not_for_us"] += 1
            return
        try:
            self._cmd_set_mode([msg.base_mode, (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF])
        except _Rejected as rejected:
            event = CommandRejected(mavlink.MAV_CMD_DO_SET_MODE, rejected.result, rejected.reason)
            self._announce(event, rejected.reason)

    def _on_command(self, msg, now, link) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        if msg.get_type() == "COMMAND_INT":  # x, y carry lat/lon as integers; z is param 7
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        else:
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        handler = self._commands.get(msg.command)
        try:
            if handler is None:
                raise _Rejected(mavlink.MAV_RESULT_UNSUPPORTED, f"command {msg.command} unsupported")
            result = handler(params)
        except _Rejected as rejected:
            result = rejected.result
            self._after_ack.clear()
            self.counters["commands_rejected"] += 1
            event = CommandRejected(msg.command, result, rejected.reason)
            if rejected.quiet:
                self._events.append(event)
            else:
                self._announce(event, rejected.reason)
        self._send(self._mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        for msg_id in self._after_ack:
            self._send(self._builders[msg_id]())
        self._after_ack.clear()

    def _on_param_request_list(self, msg, now, link) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            for index, name in enumerate(self.params_table):
                self._send_param(name, index)

    def _on_param_request_read(self, msg, now, link) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        names = list(self.params_table)
        if msg.param_index < 0:
            name = msg.param_id
        else:
            name = names[msg.param_index] if msg.param_index < len(names) else None
        if name in self.params_table:
            self._send_param(name)
        else:
            self._drop("unknown_param")

    def _on_param_set(self, msg, now, link) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        param = self.params_table.get(msg.param_id)
        if param is None:
            return self._drop("unknown_param")
        value = self._value_of(param, msg.param_value)
        if not math.isfinite(value):
            self._drop("non_finite_param")
        elif param.writable:
            self._set_param(msg.param_id, param, float(value))
        else:
            self.counters["read_only_param"] += 1
        self._send_param(msg.param_id)  # the value it now has says whether the set took

    def _set_param(self, name: str, param: _Param, value: float) -> None:
        """Take a new value unless it leaves the manual modes unflyable (then it stays, and says why)."""
        old, param.value = param.value, value
        try:
            self._stick_params, self._position_limits = self._manual_params()
        except ValueError as error:
            param.value = old
            self._drop("bad_param_value")
            self._send(self._mav.statustext_encode(mavlink.MAV_SEVERITY_WARNING, f"{name}: {error}"[:50].encode()))

    def _on_manual_control(self, msg, now, link) -> None:
        """MANUAL_CONTROL for us (target 0 or our system, as PX4 checks): the sticks the manual modes fly."""
        if msg.target not in (0, self.system_id):
            self.counters["not_for_us"] += 1
            return
        if not axes_in_range(msg.x, msg.y, msg.z, msg.r):
            return self._drop("stick_out_of_range")
        self.sticks = sticks_from_axes(msg.x, msg.y, msg.z, msg.r).filled(self.sticks)
        self._sticks_time = now
        if self.mode.is_manual:
            self.setpoints_accepted += 1

    def _on_mission(self, msg, now, link) -> None:
        """The mission protocol, addressed as PX4 requires: our system, and us, the mission planner or all."""
        if msg.target_system == self.system_id and msg.target_component in (
            0, self.component_id, mavlink.MAV_COMP_ID_MISSIONPLANNER
        ):
            for answer in self.missions.answer(msg, now):
                self._send(answer)
        else:
            self.counters["not_for_us"] += 1

    def _on_timesync(self, msg, now, link) -> None:
        if msg.tc1 == 0:  # a request: answer with our clock in tc1
            self._send(self._mav.timesync_encode(int(now * 1e9), msg.ts1))

    def _on_ping(self, msg, now, link) -> None:
        if msg.target_system == 0:  # a request, not someone's reply
            self._send(self._mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    _handlers = {
        "HEARTBEAT": _on_heartbeat,
        "SET_ATTITUDE_TARGET": _on_set_attitude_target,
        "MANUAL_CONTROL": _on_manual_control,
        "SET_MODE": _on_set_mode,
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "TIMESYNC": _on_timesync,
        "PING": _on_ping,
        **dict.fromkeys(MISSION_MESSAGES, _on_mission),
    }

    # ------------------------------------------------------------------ commands (params are p1..p7)

    @staticmethod
    def _finite(params, *indices) -> list[float]:
        """The 1-based params a command needs; NaN/inf there rejects the command."""
        values = [params[i - 1] for i in indices]
        if not all(math.isfinite(v) for v in values):
            raise _Rejected(mavlink.MAV_RESULT_DENIED, f"non-finite param in {list(indices)}")
        return values

    def _cmd_arm_disarm(self, params) -> int:
        (arm,) = self._finite(params, 1)
        force = params[1] == FORCE_MAGIC
        if not arm and not self.landed and not force:
            raise _Rejected(mavlink.MAV_RESULT_DENIED, "disarm refused: not landed")
        if arm and not self.armed and not force and self.mode.is_manual:
            self._check_manual_arming()
        self._set_armed(bool(arm), "external command")
        return mavlink.MAV_RESULT_ACCEPTED

    def _check_manual_arming(self) -> None:
        """PX4's pre-arm checks of a manual mode: manual control present, throttle where it must be."""
        if not self._manual_control_live():
            raise _Rejected(mavlink.MAV_RESULT_DENIED, "Arming denied: no manual control")
        climb_rate_mode = self.mode in (FlightMode.ALTCTL, FlightMode.POSCTL)
        if climb_rate_mode and self.sticks.throttle > THROTTLE_ABOVE_CENTRE:
            raise _Rejected(mavlink.MAV_RESULT_DENIED, "Arming denied: throttle above center")
        if not climb_rate_mode and self.sticks.throttle >= THROTTLE_LOW:
            raise _Rejected(mavlink.MAV_RESULT_DENIED, "Arming denied: high throttle")

    def _cmd_set_mode(self, params) -> int:
        base, main = self._finite(params, 1, 2)
        sub = params[2] if math.isfinite(params[2]) else 0
        if not int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise _Rejected(mavlink.MAV_RESULT_DENIED, "only PX4 custom modes are supported")
        try:
            mode = FlightMode((int(main), int(sub) if int(main) == 4 else 0))
        except ValueError:
            raise _Rejected(mavlink.MAV_RESULT_DENIED, f"mode {int(main)}.{int(sub)} not supported") from None
        if mode is FlightMode.TAKEOFF:
            self._cmd_takeoff([math.nan] * 7)
        elif mode is FlightMode.OFFBOARD and self.time - self._setpoint_time > self._param("COM_OF_LOSS_T"):
            raise _Rejected(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "offboard refused: no setpoint stream")
        elif mode.is_manual and not self._manual_control_live():
            raise _Rejected(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, f"{mode.name} refused: no manual control")
        else:
            self._set_mode(mode, "external command")
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_takeoff(self, params) -> int:
        """NAV_TAKEOFF: param 7 is the AMSL altitude; NaN takes MIS_TAKEOFF_ALT above home."""
        altitude = params[6]
        if math.isinf(altitude):
            raise _Rejected(mavlink.MAV_RESULT_DENIED, "non-finite takeoff altitude")
        if not self.armed:
            raise _Rejected(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "takeoff refused: disarmed")
        height = self._param("MIS_TAKEOFF_ALT") if math.isnan(altitude) else altitude - self.home.alt
        self._set_mode(FlightMode.TAKEOFF, "external command")
        self._target[2] = -max(height, 0.5)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_land(self, params) -> int:
        self._set_mode(FlightMode.LAND, "external command")
        return mavlink.MAV_RESULT_ACCEPTED

    def _message_id(self, value: float, quiet: bool = False) -> int:
        if int(value) not in self._builders:
            raise _Rejected(mavlink.MAV_RESULT_DENIED, f"message {int(value)} not available", quiet)
        return int(value)

    def _cmd_set_message_interval(self, params) -> int:
        msg_id, interval_us = self._finite(params, 1, 2)
        msg_id = self._message_id(msg_id)
        if interval_us < 0:
            self.intervals[msg_id] = 0.0
        elif interval_us == 0:
            self.intervals[msg_id] = self.default_intervals[msg_id]
        else:
            self.intervals[msg_id] = max(interval_us * 1e-6, DT)
        self._next_due[msg_id] = self.time
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, params) -> int:
        (msg_id,) = self._finite(params, 1)
        self._after_ack.append(self._message_id(msg_id, quiet=True))  # PX4: DENIED, no text
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_request_autopilot_version(self, params) -> int:
        self._after_ack.append(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_request_protocol_version(self, params) -> int:
        self._after_ack.append(MAVLINK_MSG_ID_PROTOCOL_VERSION)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_get_home_position(self, params) -> int:
        self._after_ack.append(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        return mavlink.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ parameters

    def _make_params(self) -> dict[str, _Param]:
        """A small real parameter set; the vehicle's physics are read-only, behaviour knobs writable."""
        p = self.params
        read_only = {
            "MAV_SYS_ID": (self.system_id, True),
            "SYS_AUTOSTART": (4001, True),  # PX4's generic quadrotor airframe
            "MPC_THR_HOVER": (p.hover_thrust / p.max_thrust, False),
            "MPC_TILTMAX_AIR": (math.degrees(p.max_tilt), False),
            "MC_ROLLRATE_MAX": (math.degrees(p.max_tilt_rate), False),
            "MC_PITCHRATE_MAX": (math.degrees(p.max_tilt_rate), False),
            "MC_YAWRATE_MAX": (math.degrees(p.max_yaw_rate), False),
            "SIM_MASS": (p.mass, False),
            "SIM_MAX_THRUST": (p.max_thrust, False),
        }
        sticks = StickParams(tilt_max=p.max_tilt).to_params()
        del sticks["MPC_THR_HOVER"]  # the physics' own, above
        limits = PositionLimits()
        writable = {
            **{name: (value, name == "MPC_THR_CURVE") for name, value in sticks.items()},
            "MPC_THR_MIN": (limits.thr_min, False),
            "MPC_VEL_MANUAL": (limits.vel_manual, False),
            "MPC_XY_MAN_EXPO": (limits.xy_expo, False),
            "COM_RC_LOSS_T": (0.5, False),  # s without MANUAL_CONTROL in a manual mode before the failsafe
            "NAV_RCL_ACT": (2, True),  # its action: 1 hold, 2 return, 3 land
            "COM_OF_LOSS_T": (0.5, False),  # s without setpoints before the offboard failsafe
            "COM_OBL_RC_ACT": (5, True),  # offboard-loss action: 4 land, 5 hold
            "COM_DISARM_LAND": (2.0, False),  # s landed before auto-disarm
            "MIS_TAKEOFF_ALT": (2.5, False),  # m above home
            "MPC_TKO_SPEED": (1.5, False),  # m/s climb in TAKEOFF
            "MPC_LAND_SPEED": (0.7, False),  # m/s descent in LAND
        }
        table = {name: _Param(float(v), is_int, False) for name, (v, is_int) in read_only.items()}
        table.update({name: _Param(float(v), is_int, True) for name, (v, is_int) in writable.items()})
        return table

    def _manual_params(self) -> tuple[StickParams, PositionLimits]:
        """The manual modes' parameters from the table; ValueError when they cannot be flown."""
        sticks = StickParams.from_params({name: self._param(name) for name in STICK_PARAMS})
        limits = PositionLimits(self._param("MPC_THR_MIN"), sticks.thr_max, self._param("MPC_VEL_MANUAL"),
                                self._param("MPC_XY_MAN_EXPO"))
        if not 0.0 <= limits.thr_min < limits.thr_max:
            raise ValueError("need 0 <= MPC_THR_MIN < MPC_THR_MAX")
        if limits.vel_manual <= 0.0 or not 0.0 <= limits.xy_expo <= 1.0:
            raise ValueError("need MPC_VEL_MANUAL > 0 and MPC_XY_MAN_EXPO in [0, 1]")
        if int(self._param("NAV_RCL_ACT")) not in RC_LOSS_ACTIONS or self._param("COM_RC_LOSS_T") <= 0.0:
            raise ValueError(f"need NAV_RCL_ACT in {sorted(RC_LOSS_ACTIONS)} and COM_RC_LOSS_T > 0")
        return sticks, limits

    def _send_param(self, name: str, index: int | None = None) -> None:
        if index is None:
            index = list(self.params_table).index(name)
        value, kind = self._wire_value(self.params_table[name])
        self._send(self._mav.param_value_encode(name.encode(), value, kind, len(self.params_table), index))

    @staticmethod
    def _wire_value(param: _Param) -> tuple[float, int]:
        """PARAM_VALUE's (value, type) of a parameter: PX4 sends integers bytewise in the float field."""
        if param.is_int:
            return struct.unpack("<f", struct.pack("<i", int(param.value)))[0], mavlink.MAV_PARAM_TYPE_INT32
        return param.value, mavlink.MAV_PARAM_TYPE_REAL32

    @staticmethod
    def _value_of(param: _Param, wire: float) -> float:
        """The value a PARAM_SET's float carries for ``param`` (PX4: an integer's bytes)."""
        return struct.unpack("<i", struct.pack("<f", wire))[0] if param.is_int else wire

    # ------------------------------------------------------------------ telemetry

    @property
    def _boot_ms(self) -> int:
        return int(self.time * 1000)

    def _geodetic_e7(self) -> tuple[int, int, float]:
        lat, lon, alt = self.home.geodetic(*self.x[:3])
        return round(lat * 1e7), round(lon * 1e7), alt

    def _heartbeat(self):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _BASE_MODE[self.mode]
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return self._mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, self.mode.custom_mode, state
        )

    def _sys_status(self):
        errors = min(self.counters["bad_frame"], 65535)
        return self._mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 100, 16200, -1, 100, 0, errors, 0, 0, 0, 0)

    def _gps_raw_int(self):
        lat, lon, alt = self._geodetic_e7()
        speed = math.hypot(self.x[3], self.x[4])
        cog = round(math.degrees(math.atan2(self.x[4], self.x[3])) % 360 * 100) % 36000
        return self._mav.gps_raw_int_encode(
            int(self.time * 1e6), mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, round(alt * 1000),
            80, 120, round(speed * 100), cog, 12, round(alt * 1000), 500, 800, 100, 0,
        )

    def _attitude(self):
        return self._mav.attitude_encode(self._boot_ms, *self.x[6:12])

    def _attitude_quaternion(self):
        return self._mav.attitude_quaternion_encode(self._boot_ms, *quaternion_from_euler(*self.x[6:9]), *self.x[9:12])

    def _local_position_ned(self):
        return self._mav.local_position_ned_encode(self._boot_ms, *self.x[:6])

    def _global_position_int(self):
        lat, lon, alt = self._geodetic_e7()
        vel_cm = [round(v * 100) for v in self.x[3:6]]
        heading = round(math.degrees(self.x[8]) % 360 * 100) % 36000
        return self._mav.global_position_int_encode(
            self._boot_ms, lat, lon, round(alt * 1000), round(-self.x[2] * 1000), *vel_cm, heading
        )

    def _attitude_target(self):
        roll, pitch, yaw_rate, thrust = self.u
        yaw = self._setpoint.yaw if self.mode is FlightMode.OFFBOARD and self._setpoint.yaw is not None else self.x[8]
        q = quaternion_from_euler(roll, pitch, yaw)
        mask = IGNORE_ROLL_RATE | IGNORE_PITCH_RATE
        normalised = thrust / self.params.max_thrust
        return self._mav.attitude_target_encode(self._boot_ms, mask, q, 0.0, 0.0, yaw_rate, normalised)

    def _protocol_version(self):
        """MAVLink 2.0, accepting 1.0 to 2.0 (PX4's answer; the spec and library hashes are left 0)."""
        return MAVLink_protocol_version_message(200, 100, 200, [0] * 8, [0] * 8)

    def _home_position(self):
        return self._mav.home_position_encode(
            round(self.home.lat * 1e7), round(self.home.lon * 1e7), round(self.home.alt * 1000),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self.time * 1e6),
        )

    def _extended_sys_state(self):
        if self.landed:
            state = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif self.mode is FlightMode.TAKEOFF:
            state = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif self.mode is FlightMode.LAND:
            state = mavlink.MAV_LANDED_STATE_LANDING
        else:
            state = mavlink.MAV_LANDED_STATE_IN_AIR
        return self._mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, state)

    version = PX4_VERSION  # what AUTOPILOT_VERSION reports, and its capabilities
    capabilities = (
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT  # as PX4: QGroundControl then loads the fence and
        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE  # rally lists too (sim.missions answers all three)
        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    )

    def _autopilot_version(self):
        major, minor, patch = self.version
        version = major << 24 | minor << 16 | patch << 8 | 255  # 255: FIRMWARE_VERSION_TYPE_OFFICIAL
        return self._mav.autopilot_version_encode(
            self.capabilities, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.system_id
        )
