"""ALTCTL's climb rate <-> the decision core's thrust (copilot.skills.climb)."""

import numpy as np
import pytest

from copilot.skills.blend import VehicleSpec
from copilot.skills.climb import as_thrust, blended_climb
from sim.control import VEL_GAIN

VEHICLE = VehicleSpec()


def test_the_climb_gain_is_the_built_in_vehicles_altitude_loop():
    assert VEHICLE.climb_gain == VEL_GAIN


def test_holding_the_climb_rate_level_is_hover_thrust_and_a_faster_climb_more():
    x = np.zeros(12)
    x[5] = -1.0  # climbing at 1 m/s
    hover = VEHICLE.mass * VEHICLE.gravity
    assert as_thrust(np.array([0, 0, 0.3, 1.0]), x, VEHICLE)[3] == pytest.approx(hover)
    assert as_thrust(np.array([0, 0, 0, 2.0]), x, VEHICLE)[3] > hover
    tilted = as_thrust(np.array([0.3, 0, 0, 1.0]), x, VEHICLE)
    assert tilted[3] == pytest.approx(hover / np.cos(0.3)) and tilted[0] == 0.3


def test_the_blend_is_the_pilots_climb_at_alpha_one_and_the_mpcs_at_zero():
    x = np.zeros(12)
    x[5] = 0.5  # sinking at 0.5 m/s
    u_a = np.array([0.0, 0.0, 0.0, VEHICLE.mass * (VEHICLE.gravity + 1.0)])  # asks 1 m/s^2 up
    assert blended_climb(1.0, 2.0, u_a, x, VEHICLE) == pytest.approx(2.0)
    assert blended_climb(0.0, 2.0, u_a, x, VEHICLE) == pytest.approx(-0.5 + 1.0 / VEHICLE.climb_gain)
    assert blended_climb(0.5, 2.0, u_a, x, VEHICLE) == pytest.approx(0.5 * 2.0 + 0.5 * (-0.5 + 1.0 / VEHICLE.climb_gain))
