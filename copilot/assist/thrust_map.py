"""The thrust map U (paper eq. 24) and its inverse U^-1 (eq. 21), batched.

U takes an attitude and a thrust to the NED acceleration of the vehicle:

    a = -(T / m) R(yaw) [cos(roll) sin(pitch), -sin(roll), cos(roll) cos(pitch)]^T + [0, 0, g]

U^-1 takes a desired NED acceleration and the current yaw back to (roll, pitch, thrust).
The thrust vector that produces ``a`` is ``t = m ([0, 0, g] - a)``; a real vehicle cannot
give every ``t``, so the inverse saturates in a stated order:

1. vertical first: the vertical thrust ``t_d`` is clamped to ``[0, max_thrust]`` (asking
   to fall faster than gravity gives zero thrust, level);
2. then horizontal: the horizontal thrust is scaled down, keeping its direction, to what
   the tilt cone (``max_tilt``) and the remaining thrust (``max_thrust``) allow.

Inside the limits ``U(U^-1(a)) = a`` exactly. Anything with ``mass``, ``gravity``,
``max_thrust`` and ``max_tilt`` attributes describes the vehicle (``sim.dynamics``'s
``MultirotorParams`` does), so this module needs no simulator.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["VehicleLimits", "accel_from_attitude", "attitude_from_accel"]


class VehicleLimits(Protocol):
    mass: float  # kg
    gravity: float  # m/s^2
    max_thrust: float  # N
    max_tilt: float  # rad


def accel_from_attitude(roll, pitch, yaw, thrust, vehicle: VehicleLimits) -> np.ndarray:
    """U: attitude (rad) and thrust (N), each shape (N,), to NED acceleration (N, 3)."""
    roll, pitch, yaw, thrust = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (roll, pitch, yaw, thrust)))
    forward = np.cos(roll) * np.sin(pitch)
    right = -np.sin(roll)
    cy, sy = np.cos(yaw), np.sin(yaw)
    specific = thrust / vehicle.mass
    return np.stack(
        [
            -specific * (cy * forward - sy * right),
            -specific * (sy * forward + cy * right),
            vehicle.gravity - specific * np.cos(roll) * np.cos(pitch),
        ],
        axis=-1,
    )


def attitude_from_accel(accel, yaw, vehicle: VehicleLimits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """U^-1: NED acceleration (N, 3) and yaw (N,) to (roll, pitch, thrust), saturated as above."""
    accel = np.atleast_2d(np.asarray(accel, dtype=float))
    yaw = np.asarray(yaw, dtype=float)
    if yaw.shape != accel.shape[:1]:
        yaw = np.broadcast_to(yaw, accel.shape[:1])
    m = vehicle.mass
    # T R(yaw) b = m (g - a): the thrust vector, resolved in the yaw frame.
    cy, sy = np.cos(yaw), np.sin(yaw)
    t_n, t_e = -m * accel[:, 0], -m * accel[:, 1]
    t_fwd = cy * t_n + sy * t_e
    t_right = -sy * t_n + cy * t_e
    # np.minimum/np.maximum rather than np.clip: several times faster on the MPC's single row.
    t_vert = np.minimum(np.maximum(m * (vehicle.gravity - accel[:, 2]), 0.0), vehicle.max_thrust)

    horizontal = np.hypot(t_fwd, t_right)
    budget = np.minimum(
        t_vert * np.tan(vehicle.max_tilt),
        np.sqrt(np.maximum(vehicle.max_thrust**2 - t_vert**2, 0.0)),
    )
    scale = np.where(horizontal > budget, budget / np.maximum(horizontal, 1e-12), 1.0)
    t_fwd, t_right = t_fwd * scale, t_right * scale

    thrust = np.sqrt(t_fwd**2 + t_right**2 + t_vert**2)
    safe = np.maximum(thrust, 1e-12)
    # t / T is body z (down) in the yaw frame: [cos r sin p, -sin r, cos r cos p].
    roll = np.arcsin(np.minimum(np.maximum(-t_right / safe, -1.0), 1.0))
    pitch = np.arctan2(t_fwd, t_vert)
    idle = thrust < 1e-9
    return np.where(idle, 0.0, roll), np.where(idle, 0.0, pitch), thrust
