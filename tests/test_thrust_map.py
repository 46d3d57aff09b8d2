"""U and U^-1: round trip inside the limits, the stated saturation order outside."""

import numpy as np
import pytest

from copilot.assist.thrust_map import accel_from_attitude, attitude_from_accel
from sim.dynamics import DT, MultirotorParams, hover_state, step

V = MultirotorParams()


def test_round_trip_inside_limits():
    rng = np.random.default_rng(0)
    accel = rng.uniform(-3.0, 3.0, size=(500, 3))
    yaw = rng.uniform(-np.pi, np.pi, size=500)
    roll, pitch, thrust = attitude_from_accel(accel, yaw, V)
    np.testing.assert_allclose(accel_from_attitude(roll, pitch, yaw, thrust, V), accel, atol=1e-9)


def test_hover_is_level_at_mg():
    roll, pitch, thrust = attitude_from_accel([[0.0, 0.0, 0.0]], [1.0], V)
    assert roll[0] == pytest.approx(0.0) and pitch[0] == pytest.approx(0.0)
    assert thrust[0] == pytest.approx(V.mass * V.gravity)


def test_forward_accel_pitches_nose_down_and_right_rolls_right():
    roll, pitch, _ = attitude_from_accel([[2.0, 0.0, 0.0], [0.0, 2.0, 0.0]], [0.0, 0.0], V)
    assert pitch[0] < 0 and roll[0] == pytest.approx(0.0)
    assert roll[1] > 0 and pitch[1] == pytest.approx(0.0)


def test_saturation_keeps_vertical_first_then_tilt():
    # Huge horizontal demand at hover: vertical stays exact, tilt ends on the cone.
    roll, pitch, thrust = attitude_from_accel([[30.0, 0.0, 0.0]], [0.0], V)
    a = accel_from_attitude(roll, pitch, 0.0, thrust, V)[0]
    assert a[2] == pytest.approx(0.0, abs=1e-9)
    assert abs(pitch[0]) == pytest.approx(V.max_tilt)
    # More climb than the motors give: thrust saturates, attitude level.
    roll, pitch, thrust = attitude_from_accel([[0.0, 0.0, -50.0]], [0.0], V)
    assert thrust[0] == pytest.approx(V.max_thrust) and roll[0] == 0 and pitch[0] == 0
    # Falling faster than gravity: zero thrust, level.
    roll, pitch, thrust = attitude_from_accel([[3.0, 0.0, 20.0]], [0.0], V)
    assert thrust[0] == 0 and roll[0] == 0 and pitch[0] == 0
    # Never beyond the limits, never NaN.
    rng = np.random.default_rng(1)
    roll, pitch, thrust = attitude_from_accel(rng.normal(scale=40, size=(1000, 3)), rng.normal(size=1000), V)
    assert np.isfinite([roll, pitch, thrust]).all()
    assert (np.arccos(np.cos(roll) * np.cos(pitch)) <= V.max_tilt + 1e-9).all()
    assert (thrust <= V.max_thrust + 1e-9).all() and (thrust >= 0).all()


def test_matches_the_simulator_once_attitude_settles():
    accel = np.array([[1.0, -0.5, -0.3]])
    roll, pitch, thrust = attitude_from_accel(accel, [0.4], V)
    x = hover_state(altitude=30.0, yaw=0.4)
    u = np.array([[roll[0], pitch[0], 0.0, thrust[0]]])
    for _ in range(75):
        x = step(x, u, DT, V)
    v0 = x[0, 3:6].copy()
    x = step(x, u, DT, V)
    np.testing.assert_allclose((x[0, 3:6] - v0) / DT, accel[0], atol=1e-3)
