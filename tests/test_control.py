"""The manual modes' control laws (sim.control) on hand-made states, against hand-derived answers."""

import math

import numpy as np
import pytest

from copilot.mavlink.sticks import StickParams, Sticks, decode_stabilized
from sim.control import ManualController, PositionLimits
from sim.dynamics import MultirotorParams

PARAMS, STICKS, LIMITS = MultirotorParams(), StickParams(), PositionLimits()


def airborne(yaw: float = 0.0, vd: float = 0.0) -> np.ndarray:
    x = np.zeros(12)
    x[2], x[5], x[8] = -5.0, vd, yaw
    return x


def test_altitude_holds_with_the_thrust_the_tilt_needs():
    control = ManualController()
    sticks = Sticks(roll=0.4, pitch=-0.2, throttle=0.0)
    u = control.altitude(sticks, STICKS, LIMITS, airborne(), False, PARAMS)
    tilt = decode_stabilized(sticks, STICKS)
    assert u[:3] == pytest.approx([tilt.roll, tilt.pitch, 0.0])
    assert u[3] == pytest.approx(PARAMS.mass * PARAMS.gravity / (math.cos(u[0]) * math.cos(u[1])))
    assert control.altitude_lock == -5.0  # at rest with no demand: locked where it is


def test_altitude_brakes_before_it_locks_and_clamps_the_thrust():
    control = ManualController()
    u = control.altitude(Sticks(throttle=0.0), STICKS, LIMITS, airborne(vd=-4.0), False, PARAMS)
    assert control.altitude_lock is None  # still climbing at 4 m/s: brake first
    assert u[3] == pytest.approx(LIMITS.thr_min * PARAMS.max_thrust)  # braking hard, floored at MPC_THR_MIN
    full = control.altitude(Sticks(throttle=1.0), STICKS, LIMITS, airborne(vd=2.0), False, PARAMS)  # falling
    assert full[3] == pytest.approx(LIMITS.thr_max * PARAMS.max_thrust)


def test_position_sticks_are_a_velocity_in_the_heading_frame():
    control = ManualController()
    east = airborne(yaw=math.pi / 2)  # heading east: forward stick accelerates east
    u = control.position(Sticks(pitch=1.0, throttle=0.0), STICKS, LIMITS, east, False, PARAMS)
    assert u[1] < 0.0 and u[0] == pytest.approx(0.0, abs=1e-9)  # nose down in the body frame
    assert control.position_lock is None


def test_on_the_ground_the_motors_idle_until_a_climb_is_asked():
    control = ManualController()
    x = np.zeros(12)
    for law in (control.altitude, control.position):
        assert not law(Sticks(throttle=0.05), STICKS, LIMITS, x, True, PARAMS).any()
        assert law(Sticks(throttle=0.5), STICKS, LIMITS, x, True, PARAMS)[3] > PARAMS.hover_thrust
