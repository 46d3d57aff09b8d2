"""Euler angles, quaternions and heading arithmetic shared by the proxy, the assist and the sim.

ZYX (yaw-pitch-roll) Euler angles in radians and quaternions ``[w, x, y, z]``, as MAVLink
sends them. ``wrap_angle`` works on floats and numpy arrays alike.
"""

from __future__ import annotations

import math

__all__ = ["euler_from_quaternion", "quaternion_from_euler", "wrap_angle"]


def wrap_angle(angle):
    """An angle (float or array), rad, wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def euler_from_quaternion(q) -> tuple[float, float, float]:
    """Unit quaternion [w, x, y, z] -> ZYX Euler angles (roll, pitch, yaw), rad."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad) -> quaternion (w, x, y, z)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
