"""QGroundControl's joystick on the wire: what a gamepad pilot's MANUAL_CONTROL looks like.

QGroundControl (``Joystick.cc``, ``Vehicle::sendJoystickDataThreadSafe``) polls the gamepad
at its axis frequency, 25 Hz by default, and sends every poll as one MANUAL_CONTROL to the
active vehicle: roll, pitch and yaw in -1..1 and the throttle in 0..1 (its default
"down is zero" throttle mode), each times 1000 and cast to int16, which truncates toward
zero: x = pitch, y = roll, z = throttle, r = yaw. Flight modes it changes with
MAV_CMD_DO_SET_MODE (custom mode enabled, PX4's main and sub mode in params 2 and 3).

``joystick_axes(u, params, max_thrust)`` is the gamepad position a pilot who wants
u = [roll, pitch, yaw_rate, thrust_N] holds in Stabilized (``copilot.mavlink.sticks``' inverse
mapping with the vehicle's parameters), as those int16 axes; ``ardupilot_joystick_axes`` the
same in an ArduCopter's STABILIZE (``copilot.mavlink.ardupilot_sticks``, its RC calibration's
PWM as the axes ArduCopter turns into them).
"""

from __future__ import annotations

import math

from copilot.mavlink.ardupilot_sticks import Attitude, CopterSticks, axes_of_pwm, encode_stabilize
from copilot.mavlink.sticks import Stabilized, StickParams, Sticks, encode_stabilized

__all__ = ["JOYSTICK_HZ", "ardupilot_joystick_axes", "joystick_axes", "qgc_axes"]

JOYSTICK_HZ = 25.0  # QGroundControl's default axis frequency


def qgc_axes(sticks: Sticks) -> tuple[int, int, int, int]:
    """(x, y, z, r) as QGroundControl packs them: value * 1000 cast to int16 (truncated)."""
    throttle = (sticks.throttle + 1.0) / 2.0  # -1..1 -> QGroundControl's 0..1
    return tuple(math.trunc(v * 1000.0) for v in (sticks.pitch, sticks.roll, throttle, sticks.yaw))


def joystick_axes(u, params: StickParams, max_thrust: float) -> tuple[int, int, int, int]:
    """The Stabilized gamepad axes that ask for ``u`` (clamped to what the sticks can ask)."""
    roll, pitch, yaw_rate, thrust = (float(v) for v in u)
    return qgc_axes(encode_stabilized(Stabilized(roll, pitch, yaw_rate, thrust / max_thrust), params))


def ardupilot_joystick_axes(u, sticks: CopterSticks, max_thrust: float) -> tuple[int, int, int, int]:
    """An ArduCopter's STABILIZE gamepad axes that ask for ``u`` (clamped to what the sticks can ask)."""
    roll, pitch, yaw_rate, thrust = (float(v) for v in u)
    return axes_of_pwm(encode_stabilize(Attitude(roll, pitch, yaw_rate, thrust / max_thrust), sticks), sticks)
