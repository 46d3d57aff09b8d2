"""The proxy's ``StickCodec`` for a PX4 vehicle: MANUAL_CONTROL axes <-> u, through ``copilot.mavlink.sticks``.

The stick semantics are the vehicle's own module (``sticks.py``), with the ``StickParams`` of
the vehicle's PARAM_VALUEs. What the proxy reads depends on PX4's main mode (the heartbeat's
custom_mode bits 16-23):

* MANUAL (1) and STABILIZED (7) fly Stabilized: u = [roll, pitch, yaw_rate, thrust_N], the
  decision core's own convention (thrust normalised times ``max_thrust``);
* ALTCTL (2): u = [roll, pitch, yaw_rate, climb_rate], the throttle a climb-rate demand
  (m/s, up positive) that the co-pilot blends as one.

Other modes (OFFBOARD, POSCTL, the auto modes) are not read: the vehicle ignores the sticks'
attitude there, or flies them through its own position loop. The thrust curve is read as
airborne (MPC_MANTHR_MIN at low stick): the co-pilot assists flights, not the ground run.
"""

from __future__ import annotations

import numpy as np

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

__all__ = ["Px4Sticks", "STICK_MODES"]

STICK_MODES = {"manual": "stabilized", "stabilized": "stabilized", "altctl": "altitude"}
"""PX4 main mode -> how the co-pilot reads the sticks there."""


class Px4Sticks:
    """PX4's sticks for a vehicle whose full thrust is ``max_thrust`` N."""

    params = PARAM_NAMES

    def __init__(self, max_thrust: float):
        self.max_thrust = max_thrust
        self._cached: tuple[tuple, StickParams] | None = None

    def _stick_params(self, values: dict[str, float]) -> StickParams:
        key = tuple(values[name] for name in PARAM_NAMES)
        if self._cached is None or self._cached[0] != key:
            self._cached = key, StickParams.from_params(values)
        return self._cached[1]

    @staticmethod
    def stick_mode(custom_mode: int | None) -> str | None:
        return STICK_MODES.get(main_mode_name(custom_mode))

    def decode(self, axes, values: dict[str, float], mode: str) -> np.ndarray:
        params, sticks = self._stick_params(values), sticks_from_axes(*axes)
        if mode == "altitude":
            return np.array(decode_altitude(sticks, params))
        roll, pitch, yaw_rate, thrust = decode_stabilized(sticks, params)
        return np.array([roll, pitch, yaw_rate, thrust * self.max_thrust])

    def encode(self, u, values: dict[str, float], mode: str) -> tuple[int, int, int, int]:
        params = self._stick_params(values)
        roll, pitch, yaw_rate, last = (float(v) for v in u)
        if mode == "altitude":
            sticks = encode_altitude(Altitude(roll, pitch, yaw_rate, last), params)
        else:
            sticks = encode_stabilized(Stabilized(roll, pitch, yaw_rate, last / self.max_thrust), params)
        return axes_from_sticks(sticks)
