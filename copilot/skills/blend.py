"""The blend of paper eq. (12), guarded: u = alpha u_h + (1 - alpha) u_a, inside the vehicle's limits.

``VehicleSpec`` is what the service knows of the vehicle: the thrust map's mass, gravity,
max thrust and tilt, plus the yaw-rate limit. Its defaults are the built-in simulator's
(``tests/test_decision.py`` checks they agree with ``sim.dynamics.MultirotorParams``), so
``copilot`` needs no import of ``sim`` to run.

A convex blend of two commands inside the limits is inside them; the pilot's own command may
not be, so the result is clipped to roll and pitch within ``max_tilt``, yaw rate within
``max_yaw_rate`` and thrust within ``[0, max_thrust]``, and the clip is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["VehicleSpec", "blend"]


@dataclass(frozen=True)
class VehicleSpec:
    mass: float = 1.5  # kg
    gravity: float = 9.81  # m/s^2
    max_thrust: float = 2.0 * 1.5 * 9.81  # N
    max_tilt: float = math.radians(35.0)  # rad, roll and pitch
    max_yaw_rate: float = math.radians(200.0)  # rad/s
    climb_gain: float = 2.5  # 1/s, the altitude loop's (m/s^2)/(m/s) in ALTCTL (PX4: MPC_Z_VEL_P_ACC)

    def __post_init__(self):
        object.__setattr__(self, "_high", np.array([self.max_tilt, self.max_tilt, self.max_yaw_rate, self.max_thrust]))
        object.__setattr__(self, "_low", np.array([-self.max_tilt, -self.max_tilt, -self.max_yaw_rate, 0.0]))


def blend(alpha: float, u_h: np.ndarray, u_a: np.ndarray, vehicle: VehicleSpec) -> tuple[np.ndarray, bool]:
    """(u, clipped): eq. (12) clipped into ``vehicle``'s limits; ``clipped`` says whether that changed u."""
    u = alpha * u_h + (1.0 - alpha) * u_a
    inside = np.minimum(np.maximum(u, vehicle._low), vehicle._high)
    return inside, not np.array_equal(inside, u)
