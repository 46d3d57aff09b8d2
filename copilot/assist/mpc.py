"""The MPC assist (paper II.E, eqs. 13-21): expert-distribution tracking for the double integrator.

Problem (eq. 19). For the translational state ``zeta = [p, v]`` and the double integrator of
eq. (14), ``zeta_{j+1} = A zeta_j + B U_j`` with ``A = [[I, dt I], [0, I]]``, ``B = [0; dt I]``
(the paper's matrices as printed), the plan ``U_0 .. U_{N-1}`` made at tick ``k`` minimises

    sum_{j=1..N} (p_j - mu_{k+j})^T Sigma_{k+j}^-1 (p_j - mu_{k+j})  +  rho sum_j |U_j|^2

subject to the box ``lower <= U_j <= upper`` (the ``A^u U <= b^u`` of eq. 13). Only
``U_0`` is applied, mapped to attitude and thrust by U^-1 (eq. 21, ``thrust_map``). With
this B an acceleration first moves the position two steps later, so the last planned
``U_{N-1}`` (which moves no position in the horizon) always comes out zero.

Form: sparse, not condensed. The states are decision variables and the dynamics equality
constraints (OSQP's "sparse" MPC form), so the Hessian is block diagonal: per step the 3x3
precision of that step on the position and ``rho I`` on the acceleration, which is exactly
eq. (17)'s cost, i.e. eq. (19)-(20)'s ``H = 2 (W^T W + R~)`` once the states are eliminated.
Because Sigma is time-indexed the Hessian changes every tick; in the sparse form that is 6
numbers per step written in place into ``Px`` and a banded KKT matrix to refactor, whereas
the condensed form has a dense 120 x 120 ``H = 2 (S^u^T Q S^u + R~)`` to rebuild and factor.
``bench/mpc.py`` measures both on the same states (``prediction_matrices`` builds eqs. 15-16
for that and for the tests' independent solve), with the same OSQP settings (the best ones
for either form): the sparse form is 2.6x faster at p50 and 2.2x at p99 while tracking,
3x at p50 and 1.2x at p99 when saturated, close to the 2.5x asked for.

Numerics. Positions are measured from the vehicle's current position (the dynamics are
translation invariant), so the QP's numbers stay small wherever the vehicle is, and the
state variables are offsets ``d_j = zeta_j - A^j zeta_0`` from the coasting trajectory, so
the dynamics rows (``d_{j+1} = A d_j + B U_j``, ``d_0 = 0``) and the bounds never change:
the current state enters only the linear cost. The solver is set up once; a tick writes the
window's precisions (``Px``) and the linear cost (``q``) into preallocated arrays and updates
OSQP with them.

Warm start: from the last tick's solution as it is (OSQP's own warm start), not shifted by
one step. Both were measured in closed loop (``bench/mpc.py``'s cases, OSQP iterations):
shifting the plan (re-simulated from the new state, duals shifted too) gave tracking mean
16.5 / p99 25 against 16.6 / 30 unshifted, but saturated 57 / 145 against 30 / 130. The
vehicle's attitude lags the planned acceleration, so it falls behind the prediction and the
new optimum's switching times move back by about the step the shift moves them forward. A
cold start (after a fallback or a new reference) costs 29 / 45 and 96 / 340.

The acceleration box is what U^-1 can realise exactly, so the planned ``U_0`` is also the
acceleration the command asks for (``accel_bounds``):

* vertical thrust between ``min_thrust_fraction`` of hover and ``max_thrust cos(max_tilt)``,
  i.e. ``g - t_hi/m <= a_d <= g - t_lo/m`` (NED: negative is up);
* horizontal ``|a_n|, |a_e| <= min(t_lo tan(max_tilt), sqrt(max_thrust^2 - t_hi^2)) / (m sqrt 2)``,
  so even the box's corner lies in the tilt cone and the thrust limit at every vertical
  thrust in that range.

The reference. ``mean`` (T, 3) and ``cov`` (T, 3, 3) are the expert distribution of the
active task per 50 Hz step. Past the end of the trajectory the last step is held (the
window's indices are clamped to T-1). Each covariance is symmetrised and its eigenvalues
clipped to ``[sigma_min, sigma_max]`` (m^2) before inversion: a singular or ill-conditioned
Sigma (zero spread across all demonstrations on some axis, say) becomes a stiff but finite
weight, ``1 / sigma_min``, and the QP stays well conditioned. The floor also keeps the closed
loop stable: the double integrator does not model the ~0.15 s attitude response, and with
``rho * sigma_min`` at 2e-4 s^4 the vehicle falls into a tilt limit cycle (5 cm RMSE that
never settles, on task B); at 5e-4 it settles to 1 cm. The defaults give 1e-3.

Heading. U^-1 needs the yaw; the yaw-rate channel of ``u_a`` is a proportional heading
controller, ``yaw_gain * wrap(yaw_ref - yaw)`` plus the reference's own rate as feed-forward,
clipped to ``max_yaw_rate``; with no yaw reference it is zero (hold heading).

In the loop ``solve`` never raises and never returns NaN: a malformed state, a non-finite
position, velocity or attitude (the body rates are not used), a bad step index, a solver
exception or any status but solved / solved inaccurate (the iteration or 10 ms time limit
included) gives ``ok=False``, the status in words, and the safe command: level attitude,
zero yaw rate, hover thrust. The next tick then starts the solver cold.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from copilot.assist.thrust_map import VehicleLimits, attitude_from_accel
from copilot.rotations import wrap_angle

__all__ = [
    "ACCEPTED_STATUSES",
    "Mpc",
    "MpcConfig",
    "MpcResult",
    "accel_bounds",
    "double_integrator",
    "prediction_matrices",
    "regularised_precision",
    "solver_settings",
]

# Upper triangle of a 3x3 block in CSC (column-major) order: (0,0), (0,1), (1,1), (0,2), (1,2), (2,2).
_TRIU_ROWS = np.array([0, 0, 1, 0, 1, 2])
_TRIU_COLS = np.array([0, 1, 1, 2, 2, 2])
ACCEPTED_STATUSES = {"solved", "solved inaccurate"}


@dataclass(frozen=True)
class MpcConfig:
    """Tuning of the assist; defaults follow the paper (50 Hz, N_p = 40)."""

    horizon: int = 40
    """N_p, prediction steps."""
    dt: float = 0.02
    """s, sampling time of eq. (14); the 50 Hz tick."""
    rho: float = 1.0
    """R = rho I, s^4/m^2: weight on acceleration against the dimensionless Mahalanobis term."""
    sigma_min: float = 1e-3
    """m^2, floor on each covariance eigenvalue (a 3 cm spread); caps the tracking weight (see module doc)."""
    sigma_max: float = 1e4
    """m^2, ceiling on each covariance eigenvalue; keeps the weight away from zero."""
    min_thrust_fraction: float = 0.7
    """Lowest planned vertical thrust as a fraction of hover; sets the descent and horizontal bounds."""
    yaw_gain: float = 2.0
    """1/s, proportional gain of the heading controller."""
    max_yaw_rate: float = math.radians(90.0)
    """rad/s, limit on the commanded yaw rate."""
    eps_abs: float = 1e-4
    """OSQP absolute tolerance (m, m/s, m/s^2: the QP is solved relative to the current position)."""
    eps_rel: float = 1e-4
    """OSQP relative tolerance. At 1e-3 U_0 was off by up to 0.4 m/s^2 in strafe ramps; at 1e-4, 0.01."""
    max_iter: int = 4000
    """OSQP iteration limit; reaching it is a failure (safe command)."""
    time_limit: float = 0.010
    """s, OSQP run-time limit per solve (half the 20 ms tick); reaching it is a failure."""

    def __post_init__(self):
        positive = ("dt", "rho", "sigma_min", "max_yaw_rate", "eps_abs", "eps_rel", "time_limit")
        bad = [name for name in positive if not getattr(self, name) > 0.0]
        if self.horizon < 2 or self.max_iter < 1 or not self.yaw_gain >= 0.0:
            bad.append("horizon >= 2, max_iter >= 1, yaw_gain >= 0")
        if not self.sigma_max > self.sigma_min:
            bad.append("sigma_max > sigma_min")
        if bad:
            raise ValueError(f"MpcConfig: these must be positive (or hold): {', '.join(bad)}")


@dataclass(frozen=True)
class MpcResult:
    """One tick of the assist. ``command`` is always finite and safe to send."""

    accel: np.ndarray
    """(3,) m/s^2 NED, the acceleration U_0 the command realises (zero on fallback)."""
    command: np.ndarray
    """(4,) u_a = [roll rad, pitch rad, yaw_rate rad/s, thrust N] via U^-1."""
    ok: bool
    """False when the command is the safe fallback."""
    status: str
    """OSQP's status, or why the solve was skipped or failed."""
    solve_ms: float
    """Wall time of the whole ``solve`` call (update + OSQP + U^-1), ms."""
    iterations: int
    """ADMM iterations (0 when the solver did not run)."""
    plan: np.ndarray
    """(N_p, 3) the planned accelerations U_0 .. U_{N-1} (zeros on fallback)."""


def double_integrator(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """A (6, 6) and B (6, 3) of eq. (14)."""
    eye = np.eye(3)
    a = np.block([[eye, dt * eye], [np.zeros((3, 3)), eye]])
    b = np.vstack([np.zeros((3, 3)), dt * eye])
    return a, b


def prediction_matrices(horizon: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """S^x (6N, 6) and S^u (6N, 3N) with [zeta_1 .. zeta_N] = S^x zeta_0 + S^u [U_0 .. U_{N-1}].

    Eqs. (15)-(16), indexed from the current state zeta_0 so that every U_j moves a
    predicted state. ``Mpc`` uses S^x for the coasting states its variables are measured
    from; S^u is the condensed form's, for the tests' oracle and the benchmark.
    """
    a, b = double_integrator(dt)
    powers = [np.eye(6)]
    for _ in range(horizon):
        powers.append(a @ powers[-1])
    s_x = np.vstack(powers[1:])
    s_u = np.zeros((6 * horizon, 3 * horizon))
    for row in range(horizon):
        for col in range(row + 1):
            s_u[6 * row : 6 * row + 6, 3 * col : 3 * col + 3] = powers[row - col] @ b
    return s_x, s_u


def regularised_precision(cov: np.ndarray, sigma_min: float, sigma_max: float) -> np.ndarray:
    """Sigma^-1 for (T, 3, 3) covariances, eigenvalues clipped to [sigma_min, sigma_max] first."""
    sym = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    eigval, eigvec = np.linalg.eigh(sym)
    inv = 1.0 / np.clip(eigval, sigma_min, sigma_max)
    return np.einsum("tij,tj,tkj->tik", eigvec, inv, eigvec)


def accel_bounds(vehicle: VehicleLimits, min_thrust_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The acceleration box (lower, upper), m/s^2 NED, that U^-1 realises exactly (module docstring)."""
    if not 0.0 < min_thrust_fraction < 1.0:
        raise ValueError(f"min_thrust_fraction must lie in (0, 1); got {min_thrust_fraction}")
    m, g = vehicle.mass, vehicle.gravity
    t_lo = min_thrust_fraction * m * g
    t_hi = vehicle.max_thrust * math.cos(vehicle.max_tilt)
    if t_hi <= m * g:
        raise ValueError(
            f"max_thrust cos(max_tilt) = {t_hi:.3g} N must exceed the hover thrust {m * g:.3g} N "
            "for the assist to tilt while holding altitude"
        )
    horizontal = min(t_lo * math.tan(vehicle.max_tilt), math.sqrt(vehicle.max_thrust**2 - t_hi**2)) / (m * math.sqrt(2.0))
    lower = np.array([-horizontal, -horizontal, g - t_hi / m])
    upper = np.array([horizontal, horizontal, g - t_lo / m])
    return lower, upper


def solver_settings(config: MpcConfig) -> dict:
    """OSQP settings of the assist (``bench/mpc.py`` gives the condensed form the same ones)."""
    return dict(
        verbose=False,
        eps_abs=config.eps_abs,
        eps_rel=config.eps_rel,
        max_iter=config.max_iter,
        time_limit=config.time_limit,
        warm_starting=True,
        polishing=False,
        # Convergence is checked every 5 iterations (not 25): a warm-started tick needs 10-35.
        check_termination=5,
        # No Ruiz equilibration: OSQP reruns it on every Px update (~15 us a pass), and this QP's
        # units (m, m/s, m/s^2; weights 1-1000) are balanced already. Measured on bench/mpc.py
        # against 2 passes: tracking p99 25 iterations (not 50) and 3x closer to the exact U_0;
        # saturated p99 140 (not 75), still well inside its 5 ms.
        scaling=0,
        # Adapt ADMM's rho on a 2x (not 5x) mismatch: halves the p99 iteration count here.
        adaptive_rho_tolerance=2.0,
        # Every 50 iterations, the interval OSQP's default (0) picks on a quiet machine: that rule
        # times the first solve against the setup, so under load a solver picked another interval
        # and the same state gave another command (evaluations did not repeat bit for bit).
        adaptive_rho_interval=50,
    )


class Mpc:
    """The assist for one vehicle and one active task: set up once, ``solve(state, k)`` per tick.

    ``mean`` (T, 3) m NED and ``cov`` (T, 3, 3) or (3, 3) m^2 are the expert distribution per
    step; ``yaw`` (T,) rad is the optional heading reference. ``vehicle`` needs ``mass``,
    ``gravity``, ``max_thrust`` and ``max_tilt`` (``sim.dynamics.MultirotorParams`` will do).
    Bad references raise ``ValueError`` here, at set-up, never in ``solve``.
    """

    def __init__(self, vehicle: VehicleLimits, mean, cov, yaw=None, config: MpcConfig = MpcConfig()):
        self.vehicle = vehicle
        self.config = config
        self.lower, self.upper = accel_bounds(vehicle, config.min_thrust_fraction)
        self.hover_thrust = vehicle.mass * vehicle.gravity
        n = config.horizon
        self._a, self._b = double_integrator(config.dt)
        self._steps = np.arange(1, n + 1)
        # Rows of S^x that give the coasting positions p_1 .. p_N (the states if U = 0).
        self._coasting = prediction_matrices(n, config.dt)[0].reshape(n, 6, 6)[:, :3].reshape(3 * n, 6)
        self.set_reference(mean, cov, yaw)

        # Decision vector [d_1 .. d_N, U_0 .. U_{N-1}]: d_j = zeta_j - S^x_j zeta_0 is what the plan
        # adds to the coasting state, so the dynamics rows d_{j+1} - A d_j - B U_j = 0 never
        # change; the state enters only through q. P is block diagonal, stored as its upper triangle.
        self._px = np.empty(6 * n + 3 * n)
        self._px_tracking = self._px[: 6 * n].reshape(n, 6)
        self._px[6 * n :] = 2.0 * config.rho
        self._q = np.zeros(9 * n)
        self._q_position = self._q[: 6 * n].reshape(n, 6)[:, :3]
        self._cold_x, self._cold_y = np.zeros(9 * n), np.zeros(9 * n)  # coasting, zero duals
        self._solver = osqp.OSQP()
        self._px_tracking[:] = self._precision_triu[self._window(0)]
        self._solver.setup(
            self._hessian_pattern(),
            self._q,
            self._constraint_matrix(),
            np.concatenate([np.zeros(6 * n), np.tile(self.lower, n)]),
            np.concatenate([np.zeros(6 * n), np.tile(self.upper, n)]),
            **solver_settings(config),
        )

    # -- set-up -------------------------------------------------------------------------

    def set_reference(self, mean, cov, yaw=None) -> None:
        """Switch to another task's expert distribution; the solver is kept, the warm start dropped."""
        mean = np.asarray(mean, dtype=float)
        cov = np.asarray(cov, dtype=float)
        if mean.ndim != 2 or mean.shape[1] != 3 or len(mean) == 0:
            raise ValueError(f"mean must be (T, 3) with T >= 1; got {mean.shape}")
        if cov.shape == (3, 3):
            cov = np.broadcast_to(cov, (len(mean), 3, 3))
        if cov.shape != (len(mean), 3, 3):
            raise ValueError(f"cov must be (T, 3, 3) or (3, 3) with T = {len(mean)}; got {cov.shape}")
        if yaw is not None:
            yaw = np.asarray(yaw, dtype=float)
            if yaw.shape != (len(mean),):
                raise ValueError(f"yaw must be (T,) with T = {len(mean)}; got {yaw.shape}")
        for name, values in (("mean", mean), ("cov", cov), ("yaw", yaw)):
            if values is not None and not np.isfinite(values).all():
                raise ValueError(f"{name} holds NaN or inf")
        precision = regularised_precision(cov, self.config.sigma_min, self.config.sigma_max)
        self.mean = mean
        self.yaw = yaw
        self.precision = precision
        self._precision_triu = 2.0 * precision[:, _TRIU_ROWS, _TRIU_COLS]
        self.reset()

    def set_vehicle(self, vehicle: VehicleLimits) -> None:
        """Plan for another vehicle's limits (the vehicle's parameters arrived or changed): new bounds, same solver."""
        lower, upper = accel_bounds(vehicle, self.config.min_thrust_fraction)
        n = self.config.horizon
        self._solver.update(l=np.concatenate([np.zeros(6 * n), np.tile(lower, n)]),
                            u=np.concatenate([np.zeros(6 * n), np.tile(upper, n)]))
        self.vehicle, self.lower, self.upper = vehicle, lower, upper
        self.hover_thrust = vehicle.mass * vehicle.gravity
        self.reset()

    def reset(self) -> None:
        """Forget the warm start: the next solve starts from coasting (d = 0, U = 0, zero duals)."""
        self._warm = False

    def _hessian_pattern(self) -> sp.csc_matrix:
        """P with every entry of each 3x3 position block stored, so ``Px`` keeps one layout."""
        n = self.config.horizon
        counts = np.zeros(9 * n + 1, dtype=np.int64)
        position_cols = (6 * np.arange(n)[:, None] + np.arange(3)).ravel()
        counts[position_cols + 1] = np.tile([1, 2, 3], n)
        counts[6 * n + 1 :] = 1
        indices = np.concatenate(
            [(6 * np.arange(n)[:, None] + _TRIU_ROWS).ravel(), np.arange(6 * n, 9 * n)]
        )
        return sp.csc_matrix((self._px.copy(), indices, np.cumsum(counts)), shape=(9 * n, 9 * n))

    def _constraint_matrix(self) -> sp.csc_matrix:
        n = self.config.horizon
        shift = sp.eye(n, k=-1)  # zeta_j appears in the row of zeta_{j+1}
        dynamics_states = sp.kron(sp.eye(n), sp.eye(6)) - sp.kron(shift, self._a)
        dynamics_inputs = -sp.kron(sp.eye(n), self._b)
        box = sp.hstack([sp.csc_matrix((3 * n, 6 * n)), sp.eye(3 * n)])
        return sp.vstack([sp.hstack([dynamics_states, dynamics_inputs]), box]).tocsc()

    # -- per tick ------------------------------------------------------------------------

    def _window(self, k: int) -> slice | np.ndarray:
        """Reference indices k+1 .. k+N, the last one held past the end of the trajectory."""
        if k + self.config.horizon < len(self.mean):
            return slice(k + 1, k + 1 + self.config.horizon)  # a view: no copy on most ticks
        return np.minimum(k + self._steps, len(self.mean) - 1)

    def tracking_window(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Mean (N, 3) and regularised precision (N, 3, 3) that tick ``k`` tracks."""
        idx = self._window(k)
        return self.mean[idx], self.precision[idx]

    def solve(self, state, k: int) -> MpcResult:
        """u_a for the 12-vector ``state`` at trajectory step ``k`` (eqs. 19-21). Never raises."""
        start = time.perf_counter()
        try:
            state = np.asarray(state, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return self._fallback("state is not numeric", start)
        if state.shape != (12,):
            return self._fallback(f"state must hold 12 numbers; got {state.shape[0]}", start)
        if not np.isfinite(state[:9]).all():
            return self._fallback("non-finite state", start)
        if not isinstance(k, (int, np.integer)) or k < 0:
            return self._fallback(f"bad step index {k!r}", start)
        try:
            return self._solve(state, int(k), start)
        except Exception as error:  # noqa: BLE001 - the loop must get a command whatever the solver does
            self.reset()
            return self._fallback(f"solver error: {error}", start)

    def _solve(self, state: np.ndarray, k: int, start: float) -> MpcResult:
        n = self.config.horizon
        origin = state[:3].copy()
        zeta0 = np.concatenate([np.zeros(3), state[3:6]])  # positions measured from the vehicle
        coasting = (self._coasting @ zeta0).reshape(n, 3)
        idx = self._window(k)
        self._px_tracking[:] = self._precision_triu[idx]
        # q = -2 Sigma_j^-1 (mu_j - p_coast_j): the error the plan must remove from coasting.
        target = self.mean[idx] - origin - coasting
        self._q_position[:] = -2.0 * np.matmul(self.precision[idx], target[:, :, None])[:, :, 0]
        self._solver.update(q=self._q, Px=self._px)
        if not self._warm:  # else OSQP starts from the last tick's solution (module docstring)
            self._solver.warm_start(x=self._cold_x, y=self._cold_y)
        result = self._solver.solve(raise_error=False)
        status = result.info.status
        if status not in ACCEPTED_STATUSES or not np.isfinite(result.x).all():
            self.reset()
            return self._fallback(status, start, iterations=result.info.iter)
        self._warm = True
        # OSQP meets the box only to its tolerance; the box is what U^-1 realises exactly.
        plan = np.minimum(np.maximum(result.x[6 * n :].reshape(n, 3), self.lower), self.upper)
        accel = plan[0]
        roll, pitch, thrust = attitude_from_accel(accel[None], state[8:9], self.vehicle)
        command = np.array([roll[0], pitch[0], self._yaw_rate(state[8], k), thrust[0]])
        return MpcResult(
            accel=accel,
            command=command,
            ok=True,
            status=status,
            solve_ms=1e3 * (time.perf_counter() - start),
            iterations=result.info.iter,
            plan=plan,
        )

    def _yaw_rate(self, yaw: float, k: int) -> float:
        if self.yaw is None:
            return 0.0
        last = len(self.yaw) - 1
        here, ahead = self.yaw[min(k, last)], self.yaw[min(k + 1, last)]
        feed_forward = wrap_angle(ahead - here) / self.config.dt
        rate = feed_forward + self.config.yaw_gain * wrap_angle(here - yaw)
        return max(-self.config.max_yaw_rate, min(self.config.max_yaw_rate, float(rate)))

    def _fallback(self, status: str, start: float, iterations: int = 0) -> MpcResult:
        """The safe command: level attitude, zero yaw rate, hover thrust."""
        n = self.config.horizon
        return MpcResult(
            accel=np.zeros(3),
            command=np.array([0.0, 0.0, 0.0, self.hover_thrust]),
            ok=False,
            status=status,
            solve_ms=1e3 * (time.perf_counter() - start),
            iterations=iterations,
            plan=np.zeros((n, 3)),
        )
