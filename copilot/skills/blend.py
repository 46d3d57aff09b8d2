"""The blend of paper eq. (12), guarded: u = alpha u_h + (1 - alpha) u_a, inside the vehicle's limits.

``VehicleSpec`` is what the service knows of the vehicle: the thrust map's mass, gravity,
max thrust and tilt, plus the yaw-rate limit. Its defaults are the built-in simulator's,
from :mod:`copilot.vehicle_defaults` as ``sim.dynamics.MultirotorParams``'s are, so ``copilot``
needs no import of ``sim`` to run.

A convex blend of two commands inside the limits is inside them; the pilot's own command may
not be, so the result is clipped to roll and pitch within ``max_tilt``, yaw rate within
``max_yaw_rate`` and thrust within ``[0, max_thrust]``, and the clip is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from copilot import vehicle_defaults as vehicle

__all__ = ["VehicleSpec", "blend"]


@dataclass(frozen=True)
class VehicleSpec:
    mass: float = vehicle.MASS  # kg
    gravity: float = vehicle.GRAVITY  # m/s^2
    max_thrust: float = vehicle.MAX_THRUST  # N
    max_tilt: float = vehicle.MAX_TILT  # rad, roll and pitch
    max_yaw_rate: float = vehicle.MAX_YAW_RATE  # rad/s
    climb_gain: float = 2.5  # 1/s, the altitude loop's (m/s^2)/(m/s) in ALTCTL (PX4: MPC_Z_VEL_P_ACC)

    def __post_init__(self):
        object.__setattr__(self, "_high", np.array([self.max_tilt, self.max_tilt, self.max_yaw_rate, self.max_thrust]))
        object.__setattr__(self, "_low", np.array([-self.max_tilt, -self.max_tilt, -self.max_yaw_rate, 0.0]))


def blend(alpha: float, u_h: np.ndarray, u_a: np.ndarray, vehicle: VehicleSpec) -> tuple[np.ndarray, bool]:
    """(u, clipped): eq. (12) clipped into ``vehicle``'s limits; ``clipped`` says whether that changed u."""
    u = alpha * u_h + (1.0 - alpha) * u_a
    inside = np.minimum(np.maximum(u, vehicle._low), vehicle._high)
    return inside, not np.array_equal(inside, u)
