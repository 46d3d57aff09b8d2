"""The MPC assist: the QP against independent solves, its bounds, its fallbacks, and closed loops.

The oracles build the condensed problem of eqs. (15)-(20) densely (S^x, S^u, L, W, v) and solve
it without OSQP: the paper's normal equations ``H U = -g`` when no bound is active, and
scipy's bounded-variable least squares when many are.
"""

import math

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from copilot.assist.mpc import (
    Mpc,
    MpcConfig,
    accel_bounds,
    double_integrator,
    prediction_matrices,
    regularised_precision,
)
from copilot.assist.thrust_map import accel_from_attitude
from sim.dynamics import DT, MultirotorParams, hover_state, step
from sim.rollout import rollout
from sim.tasks import TASK_NAMES, get_task

V = MultirotorParams()
N = 40
# The default 10 ms run-time limit is a real-time guard; on a shared CI box a scheduling hiccup
# would trip it, so tests lift it (timing is bench/mpc.py's business). LOOP keeps the defaults
# otherwise; TIGHT also tightens OSQP's tolerances for comparisons against the oracles.
LOOP = MpcConfig(time_limit=1.0)
TIGHT = MpcConfig(eps_abs=1e-9, eps_rel=1e-9, max_iter=100_000, time_limit=1.0)


def rotating_covariances(t: np.ndarray) -> np.ndarray:
    """Anisotropic covariances whose axes and spreads change every step (so does the Hessian)."""
    angle = 0.7 * t
    rot = np.zeros((len(t), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1] = np.cos(angle), -np.sin(angle)
    rot[:, 1, 0], rot[:, 1, 1] = np.sin(angle), np.cos(angle)
    rot[:, 2, 2] = 1.0
    spread = np.zeros((len(t), 3, 3))
    spread[:, 0, 0] = 0.01 * (1.0 + 0.8 * np.sin(t))
    spread[:, 1, 1] = 0.05
    spread[:, 2, 2] = 0.02 * (1.0 + 0.5 * np.cos(3.0 * t))
    return rot @ spread @ np.swapaxes(rot, 1, 2)


def condensed_least_squares(mpc: Mpc, state: np.ndarray, k: int):
    """W, v of eq. (20) with ||W U - v||^2 + rho ||U||^2 the cost of eq. (17)."""
    mean, precision = mpc.tracking_window(k)
    s_x, s_u = prediction_matrices(N, mpc.config.dt)
    positions = (np.arange(6 * N).reshape(N, 6)[:, :3]).ravel()
    # Sigma^-1 = L^T L with L the transposed Cholesky factor, block by block.
    big_l = np.zeros((3 * N, 3 * N))
    for j, block in enumerate(precision):
        big_l[3 * j : 3 * j + 3, 3 * j : 3 * j + 3] = np.linalg.cholesky(block).T
    w = big_l @ s_u[positions]
    v = big_l @ (mean.ravel() - s_x[positions] @ state[:6])
    return w, v


def dense_kkt_plan(mpc: Mpc, state: np.ndarray, k: int) -> np.ndarray:
    """Unconstrained optimum from the paper's H = 2 (W^T W + R~), g = -2 W^T v."""
    w, v = condensed_least_squares(mpc, state, k)
    hessian = 2.0 * (w.T @ w + mpc.config.rho * np.eye(3 * N))
    gradient = -2.0 * w.T @ v
    return np.linalg.solve(hessian, -gradient).reshape(N, 3)


def bounded_plan(mpc: Mpc, state: np.ndarray, k: int) -> np.ndarray:
    """Box-constrained optimum by bounded-variable least squares (an active-set method)."""
    w, v = condensed_least_squares(mpc, state, k)
    stacked = np.vstack([w, math.sqrt(mpc.config.rho) * np.eye(3 * N)])
    target = np.concatenate([v, np.zeros(3 * N)])
    solution = lsq_linear(stacked, target, bounds=(np.tile(mpc.lower, N), np.tile(mpc.upper, N)), method="bvls", tol=1e-12)
    return solution.x.reshape(N, 3)


def state_at(position, velocity=(0.0, 0.0, 0.0), yaw=0.0) -> np.ndarray:
    x = hover_state(yaw=yaw)[0]
    x[:3], x[3:6] = position, velocity
    return x


def test_prediction_matrices_match_a_rollout():
    rng = np.random.default_rng(0)
    zeta0, plan = rng.normal(size=6), rng.normal(size=(N, 3))
    a, b = double_integrator(DT)
    s_x, s_u = prediction_matrices(N, DT)
    predicted = (s_x @ zeta0 + s_u @ plan.ravel()).reshape(N, 6)
    zeta = zeta0
    for j, u in enumerate(plan):
        zeta = a @ zeta + b @ u
        np.testing.assert_allclose(predicted[j], zeta, atol=1e-12)


def test_unconstrained_plan_matches_the_dense_kkt_solve_tick_after_tick():
    # A gentle reference with time-varying, rotating Sigma: the Hessian changes every tick,
    # so a solver that updated only q would drift away from the oracle after the first tick.
    t = np.arange(300) * DT
    mean = np.stack([100.0 + 0.5 * np.sin(0.5 * t), -40.0 + 0.3 * t, -10.0 - 0.2 * np.cos(t)], axis=1)
    mpc = Mpc(V, mean, rotating_covariances(t), config=TIGHT)
    # The oracle reads the same window: tick k tracks steps k+1 .. k+N.
    window_mean, window_precision = mpc.tracking_window(50)
    np.testing.assert_array_equal(window_mean, mean[51 : 51 + N])
    np.testing.assert_allclose(window_precision, np.linalg.inv(rotating_covariances(t)[51 : 51 + N]), rtol=1e-9)
    rng = np.random.default_rng(1)
    for k in (0, 1, 2, 3, 50, 51):
        state = state_at(mean[k] + rng.normal(scale=0.05, size=3), rng.normal(scale=0.1, size=3))
        result = mpc.solve(state, k)
        expected = dense_kkt_plan(mpc, state, k)
        assert result.ok, result.status
        assert (expected > mpc.lower).all() and (expected < mpc.upper).all(), "no bound may be active here"
        np.testing.assert_allclose(result.plan, expected, atol=1e-5)
        np.testing.assert_allclose(result.accel, expected[0], atol=1e-5)


def test_default_tolerances_are_close_enough_to_fly():
    t = np.arange(200) * DT
    mean = np.stack([np.sin(t), 0.2 * t, -3.0 + 0 * t], axis=1)
    mpc = Mpc(V, mean, rotating_covariances(t), config=LOOP)
    state = state_at(mean[0] + [0.05, -0.03, 0.02])
    for k in range(5):
        result = mpc.solve(state, k)
        assert result.ok and np.abs(result.accel - bounded_plan(mpc, state, k)[0]).max() < 0.03


def test_saturated_plan_matches_bounded_least_squares():
    # Reference 30 m away, drifting: most of the plan rides the box.
    t = np.arange(120) * DT
    mean = np.stack([30.0 + 0 * t, -20.0 + t, -25.0 + 0 * t], axis=1)
    mpc = Mpc(V, mean, rotating_covariances(t), config=TIGHT)
    for k, state in ((0, state_at([0.0, 0.0, -5.0])), (7, state_at([1.0, -0.5, -5.5], [2.0, -1.0, -0.5]))):
        result = mpc.solve(state, k)
        expected = bounded_plan(mpc, state, k)
        on_bound = np.isclose(expected, mpc.lower, atol=1e-6) | np.isclose(expected, mpc.upper, atol=1e-6)
        assert result.ok, result.status
        assert on_bound.mean() > 0.3, "the case must saturate many bounds"
        np.testing.assert_allclose(result.plan, expected, atol=1e-4)


def test_bounds_hold_and_the_command_realises_the_planned_acceleration():
    rng = np.random.default_rng(2)
    for _ in range(20):
        mean = rng.normal(scale=20.0, size=(60, 3))  # wild, jumping references
        mpc = Mpc(V, mean, np.eye(3) * rng.uniform(0.001, 1.0), config=LOOP)
        state = state_at(rng.normal(scale=5.0, size=3), rng.normal(scale=3.0, size=3), rng.uniform(-3, 3))
        result = mpc.solve(state, int(rng.integers(0, 60)))
        assert result.ok, result.status
        assert (result.plan >= mpc.lower).all() and (result.plan <= mpc.upper).all()
        roll, pitch, yaw_rate, thrust = result.command
        realised = accel_from_attitude(roll, pitch, state[8], thrust, V)
        np.testing.assert_allclose(realised, result.accel, atol=1e-9)
        assert math.acos(math.cos(roll) * math.cos(pitch)) <= V.max_tilt + 1e-9
        assert 0.0 < thrust <= V.max_thrust


def test_accel_box_lies_inside_the_tilt_and_thrust_limits():
    lower, upper = accel_bounds(V, 0.7)
    corners = np.array([[x, y, z] for x in (lower[0], upper[0]) for y in (lower[1], upper[1]) for z in (lower[2], upper[2])])
    # U^-1 must not saturate anywhere in the box: tilt and thrust stay within the vehicle's limits.
    m, g = V.mass, V.gravity
    thrust_vectors = m * (np.array([0.0, 0.0, g]) - corners)
    tilt = np.arctan2(np.hypot(thrust_vectors[:, 0], thrust_vectors[:, 1]), thrust_vectors[:, 2])
    assert (tilt <= V.max_tilt + 1e-12).all()
    assert (np.linalg.norm(thrust_vectors, axis=1) <= V.max_thrust + 1e-9).all()
    assert lower[2] < 0.0 < upper[2] and upper[0] > 2.0, "the assist can climb, sink and move"
    with pytest.raises(ValueError, match="hover thrust"):
        accel_bounds(MultirotorParams(max_thrust=1.1 * V.hover_thrust), 0.7)
    with pytest.raises(ValueError, match="min_thrust_fraction"):
        accel_bounds(V, 1.2)


@pytest.mark.parametrize(
    "cov",
    [
        np.zeros((3, 3)),  # every demonstration identical
        np.diag([0.04, 0.0, 0.04]),  # singular on one axis
        np.outer([1.0, 2.0, 0.5], [1.0, 2.0, 0.5]) * 0.01,  # rank one
        np.diag([1e-14, 1e8, 0.02]),  # condition number 1e22
        np.array([[0.02, 0.03, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, -0.01]]),  # asymmetric, indefinite
    ],
)
def test_singular_or_ill_conditioned_sigma_is_regularised(cov):
    precision = regularised_precision(cov[None], TIGHT.sigma_min, TIGHT.sigma_max)[0]
    eigenvalues = np.linalg.eigvalsh(precision)
    np.testing.assert_allclose(precision, precision.T)
    assert (eigenvalues >= 1 / TIGHT.sigma_max - 1e-12).all() and (eigenvalues <= 1 / TIGHT.sigma_min + 1e-9).all()
    mean = np.tile([0.3, -0.2, -3.0], (80, 1))
    mpc = Mpc(V, mean, cov, config=TIGHT)
    state = state_at([0.0, 0.0, -3.1], [0.1, 0.0, 0.0])
    result = mpc.solve(state, 0)
    assert result.ok and np.isfinite(result.command).all()
    np.testing.assert_allclose(result.plan, bounded_plan(mpc, state, 0), atol=1e-4)


def test_bad_references_are_refused_at_setup():
    mean = np.zeros((10, 3))
    for kwargs, match in (
        (dict(mean=np.zeros((10, 2)), cov=np.eye(3)), "mean"),
        (dict(mean=np.zeros((0, 3)), cov=np.eye(3)), "mean"),
        (dict(mean=mean, cov=np.ones((9, 3, 3))), "cov"),
        (dict(mean=mean, cov=np.full((3, 3), np.nan)), "cov holds NaN"),
        (dict(mean=np.full((10, 3), np.inf), cov=np.eye(3)), "mean holds NaN"),
        (dict(mean=mean, cov=np.eye(3), yaw=np.zeros(4)), "yaw"),
    ):
        with pytest.raises(ValueError, match=match):
            Mpc(V, **kwargs)


@pytest.mark.parametrize(
    "field", [dict(horizon=1), dict(dt=0.0), dict(rho=-1.0), dict(sigma_min=0.0), dict(sigma_min=1.0, sigma_max=0.5), dict(eps_rel=float("nan"))]
)
def test_bad_config_is_refused(field):
    with pytest.raises(ValueError, match="MpcConfig"):
        MpcConfig(**field)


def test_end_of_trajectory_holds_the_last_reference():
    t = np.arange(100) * DT
    mean = np.stack([t, 0.5 * t, -3.0 - 0.1 * t], axis=1)
    cov = rotating_covariances(t)
    padded = Mpc(V, np.vstack([mean, np.repeat(mean[-1:], 200, 0)]), np.vstack([cov, np.repeat(cov[-1:], 200, 0)]), config=TIGHT)
    held = Mpc(V, mean, cov, config=TIGHT)
    state = state_at(mean[80], [1.0, 0.5, -0.1])
    for k in (70, 99, 150):
        np.testing.assert_allclose(held.solve(state, k).plan, padded.solve(state, k).plan, atol=1e-6)
    # Flown well past the end, the vehicle settles on the final point.
    x = state_at(mean[90], [1.0, 0.5, -0.1])[None]
    for k in range(90, 500):
        x = step(x, held.solve(x[0], k).command[None], DT, V)
    np.testing.assert_allclose(x[0, :3], mean[-1], atol=0.02)
    np.testing.assert_allclose(x[0, 3:6], 0.0, atol=0.02)


def safe(result) -> bool:
    return (
        not result.ok
        and np.array_equal(result.command, [0.0, 0.0, 0.0, V.hover_thrust])
        and np.array_equal(result.accel, np.zeros(3))
        and np.isfinite(result.plan).all()
    )


def test_bad_input_gives_the_safe_command_and_the_next_good_tick_recovers():
    mpc = Mpc(V, np.tile([0.0, 0.0, -3.0], (50, 1)), 0.01 * np.eye(3), config=LOOP)
    good = state_at([0.5, 0.0, -3.0])
    nan_state = good.copy()
    nan_state[4] = np.nan
    inf_yaw = good.copy()
    inf_yaw[8] = np.inf
    for state, k, status in (
        (nan_state, 0, "non-finite"),
        (inf_yaw, 0, "non-finite"),
        (good[:6], 0, "12 numbers"),
        ("not a state", 0, "not numeric"),
        (good, -1, "step index"),
        (good, 2.5, "step index"),
    ):
        result = mpc.solve(state, k)
        assert safe(result) and status in result.status and result.iterations == 0
    result = mpc.solve(good, 1)
    assert result.ok and result.accel[0] < 0.0, "it flies back towards the reference"


def test_a_solver_failure_gives_the_safe_command():
    # Too few iterations to converge on a far reference: OSQP says so, the assist falls back.
    mpc = Mpc(V, np.tile([20.0, 10.0, -3.0], (50, 1)), 0.01 * np.eye(3), config=MpcConfig(max_iter=5, time_limit=1.0))
    result = mpc.solve(state_at([0.0, 0.0, -3.0]), 0)
    assert safe(result) and result.status == "maximum iterations reached" and result.iterations == 5


def test_warm_start_from_the_last_solution_saves_iterations():
    task = get_task("B")
    warm = Mpc(V, task.position, 0.01 * np.eye(3), config=LOOP)
    cold = Mpc(V, task.position, 0.01 * np.eye(3), config=LOOP)
    warm_iterations, cold_iterations = [], []
    for k in range(300, 500):  # an arc of the helix, flown exactly
        state = state_at(task.position[k], task.velocity[k])
        cold.reset()
        warm_iterations.append(warm.solve(state, k).iterations)
        cold_iterations.append(cold.solve(state, k).iterations)
    assert np.mean(warm_iterations[1:]) < 0.8 * np.mean(cold_iterations[1:])


def test_heading_controller_is_proportional_with_feed_forward_and_wraps():
    yaw_ref = np.full(50, math.radians(179.0))
    yaw_ref[20:] = math.radians(179.0) + 0.01 * np.arange(30)  # a turn at 0.5 rad/s
    mpc = Mpc(V, np.tile([0.0, 0.0, -3.0], (50, 1)), 0.01 * np.eye(3), yaw=yaw_ref, config=LOOP)
    here = state_at([0.0, 0.0, -3.0], yaw=math.radians(-179.0))  # 2 degrees past the reference
    rate = mpc.solve(here, 0).command[2]
    assert rate == pytest.approx(mpc.config.yaw_gain * math.radians(-2.0))
    turning = state_at([0.0, 0.0, -3.0], yaw=yaw_ref[25] - 2 * math.pi)
    assert mpc.solve(turning, 25).command[2] == pytest.approx(0.01 / DT)
    far = state_at([0.0, 0.0, -3.0], yaw=0.0)
    assert abs(mpc.solve(far, 0).command[2]) == pytest.approx(mpc.config.max_yaw_rate)
    no_reference = Mpc(V, np.tile([0.0, 0.0, -3.0], (50, 1)), 0.01 * np.eye(3), config=LOOP)
    assert no_reference.solve(far, 0).command[2] == 0.0


def fly(mpc: Mpc, start: np.ndarray, ticks: int) -> tuple[np.ndarray, list]:
    """Closed loop with the real simulator; returns positions (ticks, 3) and the results."""
    results = []

    def assist(k, x):
        results.append(mpc.solve(x[0], k))
        return results[-1].command[None]

    return rollout(start, assist, ticks, V).states[0, :, :3], results


def helix(t: np.ndarray) -> np.ndarray:
    """3 m radius, 12 s period, climbing 0.25 m/s, eased in from rest over 4 s."""
    ease = np.where(t < 4.0, t**2 / 8.0, t - 2.0)  # phase time: velocity ramps 0 -> 1 over 4 s
    angle = 2 * math.pi * ease / 12.0
    return np.stack([3.0 * np.sin(angle), 3.0 * (1.0 - np.cos(angle)), -3.0 - 0.25 * ease], axis=1)


def hover_strafe(t: np.ndarray) -> np.ndarray:
    """Hover 2 s, strafe 4 m east in 3 s, hover, then climb 2 m while moving 5 m south-west."""
    def blend(t0, t1):
        s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
        return s**3 * (10 - 15 * s + 6 * s**2)
    east = 4.0 * blend(2.0, 5.0) - 4.0 * blend(7.0, 11.0)
    north = -3.0 * blend(7.0, 11.0)
    down = -3.0 - 2.0 * blend(7.0, 11.0)
    return np.stack([north, east, down], axis=1)


@pytest.mark.parametrize("reference", [helix, hover_strafe])
def test_closed_loop_with_the_simulator_tracks_a_reference(reference):
    t = np.arange(int(16.0 / DT)) * DT
    mean = reference(t)
    positions, results = fly(Mpc(V, mean, 0.01 * np.eye(3), config=LOOP), state_at(mean[0]), len(t))
    rmse = float(np.sqrt(np.mean(np.sum((positions - mean) ** 2, axis=1))))
    print(f"{reference.__name__}: closed-loop RMSE {rmse:.3f} m over {len(t)} ticks")
    assert all(r.ok for r in results)
    assert rmse < 0.1


def test_closed_loop_stays_stable_when_sigma_is_singular():
    # Zero spread everywhere: the floor sigma_min sets the stiffest weight the loop tolerates.
    t = np.arange(int(16.0 / DT)) * DT
    mean = helix(t)
    positions, results = fly(Mpc(V, mean, np.zeros((3, 3)), config=LOOP), state_at(mean[0] + [0.3, -0.3, 0.2]), len(t))
    error = np.linalg.norm(positions - mean, axis=1)
    print(f"singular Sigma: RMSE after 3 s {np.sqrt(np.mean(error[150:] ** 2)):.3f} m")
    assert all(r.ok for r in results)
    assert np.sqrt(np.mean(error[150:] ** 2)) < 0.03, "settles instead of oscillating"


@pytest.mark.parametrize("name", TASK_NAMES)
def test_closed_loop_tracks_each_task(name):
    task = get_task(name)
    mpc = Mpc(V, task.position, 0.01 * np.eye(3), yaw=task.yaw, config=LOOP)
    positions, results = fly(mpc, state_at(task.position[0], yaw=task.yaw[0]), len(task))
    rmse = float(np.sqrt(np.mean(np.sum((positions - task.position) ** 2, axis=1))))
    worst = float(np.max(np.linalg.norm(positions - task.position, axis=1)))
    print(f"task {name}: closed-loop RMSE {rmse:.3f} m, worst {worst:.3f} m over {len(task)} ticks")
    assert all(r.ok for r in results)
    assert rmse < 0.1 and worst < 0.3


def test_switching_task_keeps_the_solver_and_drops_the_warm_start():
    mpc = Mpc(V, get_task("A").position, 0.01 * np.eye(3), config=LOOP)
    state = state_at(get_task("A").position[100])
    assert mpc.solve(state, 100).ok
    task_c = get_task("C")
    mpc.set_reference(task_c.position, 0.02 * np.eye(3), yaw=task_c.yaw)
    fresh = Mpc(V, task_c.position, 0.02 * np.eye(3), yaw=task_c.yaw, config=LOOP)
    np.testing.assert_array_equal(mpc.solve(state, 10).plan, fresh.solve(state, 10).plan)
