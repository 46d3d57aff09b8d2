"""The simulated autopilot's control laws above the attitude loop: position hold and PX4's manual modes.

Pure: state, sticks and parameters in, ``u = [roll, pitch, yaw_rate, thrust_N]`` out. The only
memory is the hold points of ALTCTL and POSCTL, kept in a ``ManualController`` the vehicle owns
(reset on every mode change), so a test can drive each law without MAVLink.

* ``track_velocity``: the built-in position/velocity controller the vehicle flies in HOLD,
  TAKEOFF, LAND and RETURN, and POSCTL uses too.
* Stabilized (MANUAL, STABILIZED): ``copilot.mavlink.sticks.decode_stabilized``, thrust in newtons.
* Altitude (ALTCTL): tilt and yaw rate as in Stabilized; the throttle stick is a climb-rate
  demand (``climb_rate_from_throttle``). A zero demand brakes to a stop and holds the altitude
  where it stopped. The thrust is what that vertical acceleration needs at the commanded tilt,
  within MPC_THR_MIN..MPC_THR_MAX.
* Position (POSCTL), PX4's "direct velocity" variant (MPC_POS_MODE 0): the roll/pitch sticks,
  through MPC_HOLD_DZ and MPC_XY_MAN_EXPO, demand a horizontal velocity up to MPC_VEL_MANUAL in
  the vehicle's heading frame (the stick vector limited to unit length, as PX4's
  ``Sticks::limitStickUnitLengthXY``); centred sticks brake and hold the position where the
  vehicle stopped. Vertical and yaw as in ALTCTL.

On the ground in ALTCTL and POSCTL the motors idle until the throttle demands a climb (PX4's
land detector keeps the vehicle landed until then).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from copilot.assist.thrust_map import attitude_from_accel
from copilot.mavlink.sticks import (
    StickParams,
    Sticks,
    climb_rate_from_throttle,
    decode_stabilized,
    expo_deadzone,
)
from sim.dynamics import MultirotorParams

__all__ = [
    "MAX_SPEED_XY", "POS_GAIN", "VEL_GAIN", "ManualController", "PositionLimits", "hold_velocity", "track_velocity",
]

POS_GAIN = 1.0  # 1/s, position error -> velocity setpoint
VEL_GAIN = 2.5  # 1/s, velocity error -> acceleration
MAX_SPEED_XY = 3.0  # m/s, horizontal speed of the automatic modes and of a position hold's return
LOCK_SPEED = 0.2  # m/s: a centred stick brakes to this speed, then holds where it is (PX4 brakes, then locks)


@dataclass(frozen=True)
class PositionLimits:
    """The PX4 parameters of ALTCTL/POSCTL beyond the sticks' meaning."""

    thr_min: float = 0.12  # MPC_THR_MIN, normalised thrust floor of the altitude controller
    thr_max: float = 1.0  # MPC_THR_MAX, its ceiling
    vel_manual: float = 10.0  # m/s; MPC_VEL_MANUAL, full-stick horizontal speed in POSCTL
    xy_expo: float = 0.6  # MPC_XY_MAN_EXPO, expo of the horizontal-velocity sticks


def track_velocity(v_ref: np.ndarray, x: np.ndarray, params: MultirotorParams) -> tuple[float, float, float]:
    """NED velocity setpoint -> (roll, pitch, thrust N) that accelerate towards it at heading ``x[8]``."""
    roll, pitch, thrust = attitude_from_accel(VEL_GAIN * (v_ref - x[3:6]), x[8], params)
    return float(roll[0]), float(pitch[0]), float(thrust[0])


def hold_velocity(target: np.ndarray, here: np.ndarray) -> np.ndarray:
    """Velocity setpoint back to a held point, horizontally no faster than MAX_SPEED_XY."""
    v_ref = POS_GAIN * (target - here)
    v_ref[:2] = np.clip(v_ref[:2], -MAX_SPEED_XY, MAX_SPEED_XY)
    return v_ref


class ManualController:
    """PX4's manual modes as control laws; holds the ALTCTL/POSCTL lock points between ticks."""

    def __init__(self):
        self.altitude_lock: float | None = None  # p_d held while the climb demand is zero
        self.position_lock: np.ndarray | None = None  # (p_n, p_e) held while the sticks are centred

    def reset(self) -> None:
        self.altitude_lock = self.position_lock = None

    def stabilized(self, sticks: Sticks, stick_params: StickParams, landed: bool,
                   params: MultirotorParams) -> np.ndarray:
        roll, pitch, yaw_rate, thrust = decode_stabilized(sticks, stick_params, landed=landed)
        return np.array([roll, pitch, yaw_rate, thrust * params.max_thrust])

    def altitude(self, sticks: Sticks, stick_params: StickParams, limits: PositionLimits, x: np.ndarray,
                 landed: bool, params: MultirotorParams) -> np.ndarray:
        roll, pitch, yaw_rate, _ = decode_stabilized(sticks, stick_params)
        climb = climb_rate_from_throttle(sticks.throttle, stick_params)
        thrust_range = limits.thr_min * params.max_thrust, limits.thr_max * params.max_thrust
        return self.hold_altitude(roll, pitch, yaw_rate, climb, thrust_range, x, landed, params)

    def hold_altitude(self, roll: float, pitch: float, yaw_rate: float, climb: float, thrust_range: tuple[float, float],
                      x: np.ndarray, landed: bool, params: MultirotorParams) -> np.ndarray:
        """An altitude mode's law: the tilt and yaw rate as asked, the thrust flying the climb-rate demand (m/s up)
        within ``thrust_range`` (N); on the ground with no climb asked the motors idle."""
        if landed and climb <= 0.0:
            self.reset()
            return np.zeros(4)
        accel_down = VEL_GAIN * (self._vertical_velocity(climb, x) - x[5])
        thrust = params.mass * (params.gravity - accel_down) / (math.cos(roll) * math.cos(pitch))
        return np.array([roll, pitch, yaw_rate, min(max(thrust, thrust_range[0]), thrust_range[1])])

    def position(self, sticks: Sticks, stick_params: StickParams, limits: PositionLimits, x: np.ndarray,
                 landed: bool, params: MultirotorParams) -> np.ndarray:
        climb = self._climb_or_idle(sticks, stick_params, landed)
        if climb is None:
            return np.zeros(4)
        forward = expo_deadzone(sticks.pitch, limits.xy_expo, stick_params.deadzone)
        right = expo_deadzone(sticks.roll, limits.xy_expo, stick_params.deadzone)
        norm = math.hypot(forward, right)
        v_ref = np.zeros(3)
        if norm == 0.0:
            if self.position_lock is None and math.hypot(x[3], x[4]) < LOCK_SPEED:
                self.position_lock = x[:2].copy()
            if self.position_lock is not None:
                v_ref[:2] = hold_velocity(self.position_lock, x[:2])
        else:
            self.position_lock = None
            forward, right = (forward / norm, right / norm) if norm > 1.0 else (forward, right)
            cy, sy = math.cos(x[8]), math.sin(x[8])
            v_ref[:2] = limits.vel_manual * np.array([cy * forward - sy * right, sy * forward + cy * right])
        v_ref[2] = self._vertical_velocity(climb, x)
        roll, pitch, thrust = track_velocity(v_ref, x, params)
        yaw_rate = sticks.yaw * stick_params.yaw_rate_max
        return np.array([roll, pitch, yaw_rate, min(thrust, limits.thr_max * params.max_thrust)])

    def _climb_or_idle(self, sticks: Sticks, stick_params: StickParams, landed: bool) -> float | None:
        """The climb-rate demand, or None on the ground while no climb is asked (motors idle, holds dropped)."""
        climb = climb_rate_from_throttle(sticks.throttle, stick_params)
        if landed and climb <= 0.0:
            self.reset()
            return None
        return climb

    def _vertical_velocity(self, climb: float, x: np.ndarray) -> float:
        """v_d setpoint: the demand; at zero demand brake, then hold the altitude where it stopped."""
        if climb != 0.0:
            self.altitude_lock = None
            return -climb
        if self.altitude_lock is None and abs(x[5]) < LOCK_SPEED:
            self.altitude_lock = float(x[2])
        return 0.0 if self.altitude_lock is None else POS_GAIN * (self.altitude_lock - x[2])
