"""The pure dynamics: equilibria, eq. (24), kinematics, limits, batching, bad input."""

import numpy as np
import pytest

from sim.dynamics import (
    DT,
    MultirotorParams,
    NonFiniteInputError,
    Wind,
    hover_state,
    is_landed,
    step,
)

PARAMS = MultirotorParams()
HOVER_T = PARAMS.hover_thrust


def fly(x, u, seconds, params=PARAMS, wind=None):
    for _ in range(int(round(seconds / DT))):
        x = step(x, u, DT, params, wind)
    return x


def command(roll=0.0, pitch=0.0, yaw_rate=0.0, thrust=HOVER_T, n=1):
    return np.tile([roll, pitch, yaw_rate, thrust], (n, 1)).astype(float)


def test_hover_equilibrium_stays_put():
    x0 = hover_state(altitude=10.0, yaw=0.7)
    x = fly(x0, command(), 20.0)
    np.testing.assert_allclose(x, x0, atol=1e-9)


def test_hover_thrust_is_half_max_by_default():
    assert HOVER_T == pytest.approx(PARAMS.mass * PARAMS.gravity)
    assert HOVER_T / PARAMS.max_thrust == pytest.approx(0.5)


def eq24(roll, pitch, yaw, thrust, params=PARAMS):
    """Eq. (24) written out independently with matrices."""
    c, s = np.cos(yaw), np.sin(yaw)
    r_yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    body = np.array([np.cos(roll) * np.sin(pitch), -np.sin(roll), np.cos(roll) * np.cos(pitch)])
    return -r_yaw @ body * thrust / params.mass + np.array([0.0, 0.0, params.gravity])


@pytest.mark.parametrize("yaw", [0.0, 0.8, -2.5])
def test_held_roll_gives_eq24_lateral_acceleration(yaw):
    roll = np.radians(15.0)
    thrust = HOVER_T / np.cos(roll)  # keeps altitude
    x = hover_state(altitude=20.0, yaw=yaw)
    x = fly(x, command(roll=roll, thrust=thrust), 1.5)  # the attitude loop settles
    np.testing.assert_allclose(x[0, 6], roll, atol=1e-4)
    v0 = x[0, 3:6].copy()
    x1 = step(x, command(roll=roll, thrust=thrust), DT, PARAMS)
    accel = (x1[0, 3:6] - v0) / DT
    np.testing.assert_allclose(accel, eq24(roll, 0.0, yaw, thrust), atol=1e-3)
    # Positive roll (right wing down) accelerates to the right of the heading.
    right = np.array([-np.sin(yaw), np.cos(yaw)])
    assert accel[:2] @ right > 2.5


def test_positive_pitch_accelerates_backwards():
    x = fly(hover_state(altitude=20.0), command(pitch=np.radians(10.0)), 1.0)
    assert x[0, 3] < -0.5  # north velocity negative with nose up at yaw 0


def test_yaw_rate_integrates_to_heading():
    rate = np.radians(30.0)
    x = hover_state(altitude=5.0)
    x = fly(x, command(yaw_rate=rate), 3.0)
    # A first-order lag falls behind by rate * tau (tau - h for the discrete lag).
    lag = PARAMS.tau_yaw - PARAMS.max_substep
    assert x[0, 8] == pytest.approx(rate * (3.0 - lag), abs=1e-4)
    assert x[0, 11] == pytest.approx(rate, rel=1e-3)  # body r at level attitude


def test_heading_wraps_to_pi():
    x = fly(hover_state(altitude=5.0), command(yaw_rate=np.radians(90.0)), 5.0)
    assert -np.pi <= x[0, 8] < np.pi


def test_body_rates_match_euler_motion():
    # Roll and yaw together: the body rates must be the Euler kinematics of the angle motion.
    x = hover_state(altitude=30.0)
    u = command(roll=np.radians(20.0), pitch=np.radians(-10.0), yaw_rate=1.0)
    x = fly(x, u, 0.1)
    x1 = step(x, u, DT, PARAMS)
    roll, pitch = (x[0, 6] + x1[0, 6]) / 2, (x[0, 7] + x1[0, 7]) / 2
    dyaw = np.angle(np.exp(1j * (x1[0, 8] - x[0, 8])))
    droll, dpitch = (x1[0, 6] - x[0, 6]) / DT, (x1[0, 7] - x[0, 7]) / DT
    p = droll - np.sin(pitch) * dyaw / DT
    q = np.cos(roll) * dpitch + np.sin(roll) * np.cos(pitch) * dyaw / DT
    r = -np.sin(roll) * dpitch + np.cos(roll) * np.cos(pitch) * dyaw / DT
    mid = (x[0, 9:12] + x1[0, 9:12]) / 2
    np.testing.assert_allclose(mid, [p, q, r], atol=0.05)


def test_thrust_limits_hold():
    x = hover_state(altitude=10.0)
    up = fly(x, command(thrust=10 * PARAMS.max_thrust), 1.0)
    top = fly(x, command(thrust=PARAMS.max_thrust), 1.0)
    np.testing.assert_allclose(up, top)  # saturated at max thrust
    down = fly(x, command(thrust=-50.0), 0.5)
    assert down[0, 5] == pytest.approx(PARAMS.gravity * 0.5)  # negative thrust = free fall


def test_tilt_limit_holds_per_axis_and_combined():
    x = hover_state(altitude=50.0)
    for u in (command(roll=1.2), command(pitch=-1.5), command(roll=0.6, pitch=0.6)):
        xs = x
        for _ in range(100):
            xs = step(xs, u, DT, PARAMS)
            tilt = np.arccos(np.cos(xs[0, 6]) * np.cos(xs[0, 7]))
            assert abs(xs[0, 6]) <= PARAMS.max_tilt + 1e-9
            assert abs(xs[0, 7]) <= PARAMS.max_tilt + 1e-9
            assert tilt <= PARAMS.max_tilt + 1e-4  # scaling both angles is exact to first order


def test_rate_limits_hold():
    x = hover_state(altitude=50.0)
    for _ in range(50):
        x = step(x, command(roll=PARAMS.max_tilt, yaw_rate=100.0), DT, PARAMS)
        assert abs(x[0, 9]) <= PARAMS.max_tilt_rate + 1e-6
        assert abs(x[0, 11]) <= PARAMS.max_yaw_rate + 1e-6


def test_ground_contact_and_landed_state():
    x = hover_state(altitude=0.0)
    assert is_landed(x).all()
    # Idle thrust on the ground: no sinking, no sliding, stays level even if roll is commanded.
    x = fly(x, command(roll=0.3, thrust=0.3 * HOVER_T), 2.0)
    assert x[0, 2] == 0.0 and np.all(x[0, 3:6] == 0.0) and x[0, 6] == 0.0
    assert is_landed(x).all()
    # A drop from 2 m lands and stops at z = 0.
    x = fly(hover_state(altitude=2.0), command(thrust=0.0), 2.0)
    assert x[0, 2] == 0.0 and is_landed(x).all()
    # Thrust above hover lifts off.
    x = fly(x, command(thrust=1.3 * HOVER_T), 1.0)
    assert x[0, 2] < -0.5 and not is_landed(x).any()


def test_batch_equals_single_steps():
    rng = np.random.default_rng(3)
    n = 64
    x = hover_state(n, altitude=5.0)
    x[:, :6] += rng.normal(scale=1.0, size=(n, 6))
    x[:, 6:9] += rng.normal(scale=0.2, size=(n, 3))
    x[:5, 2] = 0.0  # a few on the ground
    u = np.column_stack([
        rng.normal(scale=0.3, size=n), rng.normal(scale=0.3, size=n),
        rng.normal(scale=1.0, size=n), rng.uniform(0, PARAMS.max_thrust, size=n),
    ])
    batched = x
    singles = [x[i : i + 1] for i in range(n)]
    for _ in range(25):
        batched = step(batched, u, DT, PARAMS)
        singles = [step(s, u[i : i + 1], DT, PARAMS) for i, s in enumerate(singles)]
    np.testing.assert_allclose(batched, np.vstack(singles), rtol=0, atol=1e-12)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_commands_are_rejected_not_propagated(bad):
    x = hover_state(3, altitude=5.0)
    u = command(n=3)
    u[1, 0] = bad
    with pytest.raises(NonFiniteInputError, match=r"row\(s\) \[1\]") as err:
        step(x, u, DT, PARAMS)
    assert err.value.rows.tolist() == [1]
    assert np.isfinite(x).all()


def test_non_finite_state_is_rejected():
    x = hover_state(2, altitude=5.0)
    x[0, 4] = np.nan
    with pytest.raises(NonFiniteInputError, match="state"):
        step(x, command(n=2), DT, PARAMS)


def test_shape_errors_are_clear():
    with pytest.raises(ValueError, match="expected x"):
        step(np.zeros(12), np.zeros(4))


def test_wind_is_seeded_and_pushes_through_drag():
    params = MultirotorParams(drag_coeff=0.4)
    runs = []
    for _ in range(2):
        wind = Wind(1, np.random.default_rng(7), mean=(3.0, 0.0, 0.0), gust_std=0.5)
        x = hover_state(altitude=10.0)
        for _ in range(200):
            x = step(x, command(), DT, params, wind.sample(DT))
        runs.append(x)
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0][0, 3] > 1.0  # drifting downwind (north)
    # Without drag, wind has no effect: eq. (24) exactly.
    x = fly(hover_state(altitude=10.0), command(), 2.0, PARAMS, wind=np.array([5.0, 0, 0]))
    np.testing.assert_allclose(x, hover_state(altitude=10.0), atol=1e-9)
