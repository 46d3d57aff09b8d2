"""ALTCTL's throttle is a climb-rate demand; the decision core thinks in thrust. Both ways, pure.

In Altitude mode the vehicle's own loop turns the pilot's climb rate c into thrust. The
co-pilot's window and models see the thrust that loop would ask for, to first order

    T(c) = m (g + K (c - c_now)) / (cos roll cos pitch),       c_now = -v_d

(``K`` the loop's climb-rate gain, ``VehicleSpec.climb_gain``), so a stick pilot is scored like an
attitude pilot. The blend itself stays a climb rate: the MPC's vertical acceleration a_up
(from its thrust and tilt) is the climb rate ``c_a = c_now + a_up / K`` it asks for, and the
vehicle gets ``alpha c_h + (1 - alpha) c_a``, inside MPC_Z_VEL_MAX_UP/DN (the stick encoding
clamps it).
"""

from __future__ import annotations

import math

import numpy as np

from copilot.skills.blend import VehicleSpec

__all__ = ["as_thrust", "blended_climb"]


def _lift(u: np.ndarray) -> float:
    return max(math.cos(u[0]) * math.cos(u[1]), 0.1)  # the share of thrust that points up


def as_thrust(u_h: np.ndarray, x: np.ndarray | None, vehicle: VehicleSpec) -> np.ndarray:
    """[roll, pitch, yaw_rate, climb_rate] -> the same with the thrust (N) the altitude loop would ask for."""
    climb_now = 0.0 if x is None else -x[5]
    accel = vehicle.gravity + vehicle.climb_gain * (u_h[3] - climb_now)
    thrust = min(max(vehicle.mass * accel / _lift(u_h), 0.0), vehicle.max_thrust)
    return np.array([u_h[0], u_h[1], u_h[2], thrust])


def blended_climb(alpha: float, climb_h: float, u_a: np.ndarray, x: np.ndarray, vehicle: VehicleSpec) -> float:
    """``alpha climb_h + (1 - alpha) c_a``: the pilot's climb rate blended with the MPC's (m/s, up +)."""
    a_up = u_a[3] * _lift(u_a) / vehicle.mass - vehicle.gravity
    return alpha * climb_h + (1.0 - alpha) * (-x[5] + a_up / vehicle.climb_gain)
