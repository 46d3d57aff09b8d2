"""The built-in vehicle's physical limits: one home for the simulator, the blend and the proxy.

The proxy decodes a pilot's normalised thrust into newtons with ``MAX_THRUST``; if the simulator
and the co-pilot disagreed on it, u_h would be read wrong without a word, so both import it here.
"""

from __future__ import annotations

import math

MASS = 1.5  # kg
GRAVITY = 9.81  # m/s^2, along +z (down)
MAX_THRUST = 2.0 * MASS * GRAVITY  # N at normalised thrust 1.0: a 2:1 thrust-to-weight frame, hover at 0.5
MAX_TILT = math.radians(35.0)  # rad, roll and pitch
MAX_YAW_RATE = math.radians(200.0)  # rad/s
