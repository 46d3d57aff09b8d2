"""Per-solve time of the MPC assist in closed loop with the simulator, and sparse vs condensed.

Targets, one core: p99 under 1 ms while tracking, under 5 ms saturated (many
bounds active); 50 Hz leaves 20 ms for the whole tick. A solve is the whole ``Mpc.solve``
call: the in-place update, OSQP, and U^-1. Both clocks are printed: ``cpu`` is the thread's
CPU time (what the solve costs a core), ``wall`` the elapsed time, which on a shared machine
also counts the time other processes held the core.

* tracking: task C (all five sub-skills, ~81 s) with a covariance whose spread and axes
  change every step, so the Hessian really is updated on every tick;
* saturated: waypoints 40-60 m apart, switched every 6 s, so most of the plan rides the
  acceleration box.

Each case flies its whole trajectory ``--repeats`` times (the machine is shared: the repeat
with the best CPU p99 is reported, with the spread of p99 over all repeats as the noise). ``--compare`` also solves
the condensed form of eqs. (15)-(20) (dense ``H = 2 (W^T W + R~)`` rebuilt every tick, box on
U only) at the very same states, with the same OSQP settings and warm start, and prints both.
No timing is asserted anywhere; this prints figures against the targets.

    .venv/bin/python bench/mpc.py [--repeats 3] [--compare]
"""

from __future__ import annotations

import argparse
import os

# One core: keep BLAS from spreading the small products over threads.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402
from collections import Counter  # noqa: E402

import numpy as np  # noqa: E402
import osqp  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from tqdm import tqdm  # noqa: E402

from copilot.assist.mpc import ACCEPTED_STATUSES, Mpc, MpcConfig, prediction_matrices, solver_settings  # noqa: E402
from copilot.assist.thrust_map import attitude_from_accel  # noqa: E402
from sim.dynamics import DT, MultirotorParams, hover_state  # noqa: E402
from sim.rollout import rollout  # noqa: E402
from sim.tasks import get_task  # noqa: E402
from figures import Figures  # noqa: E402  # bench/figures.py: the printed figures, kept for the docs

VEHICLE = MultirotorParams()
TARGET_MS = {"tracking": 1.0, "saturated": 5.0}


def varying_covariance(t: np.ndarray) -> np.ndarray:
    """Spreads of 5-20 cm on axes that turn with time: a new 3x3 Sigma every step."""
    angle = 0.4 * t
    c, s = np.cos(angle), np.sin(angle)
    rot = np.zeros((len(t), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    spread = np.zeros_like(rot)
    spread[:, 0, 0] = (0.05 + 0.03 * np.sin(0.3 * t)) ** 2
    spread[:, 1, 1] = (0.12 + 0.08 * np.cos(0.2 * t)) ** 2
    spread[:, 2, 2] = 0.08**2
    return rot @ spread @ np.swapaxes(rot, 1, 2)


def tracking_case() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    task = get_task("C")
    return task.position, varying_covariance(task.time), task.yaw


def saturated_case() -> tuple[np.ndarray, np.ndarray, None]:
    rng = np.random.default_rng(0)
    hold = int(6.0 / DT)
    waypoints = np.cumsum(rng.choice([-1.0, 1.0], size=(10, 3)) * rng.uniform(40.0, 60.0, size=(10, 3)), axis=0)
    waypoints[:, 2] = -np.abs(waypoints[:, 2]) - 10.0  # stay well above the ground
    mean = np.repeat(waypoints, hold, axis=0)
    return mean, varying_covariance(np.arange(len(mean)) * DT), None


class CondensedMpc:
    """Eqs. (15)-(20) as printed: decision vector U only, dense H rebuilt each tick (measuring only).

    Same cost, box, origin shift, OSQP settings and warm start (the last solution) as ``Mpc``,
    so the two solve the same QP and differ only in its form.
    """

    def __init__(self, reference: Mpc):
        self.reference, n = reference, reference.config.horizon
        s_x, s_u = prediction_matrices(n, reference.config.dt)
        rows = np.arange(6 * n).reshape(n, 6)[:, :3].ravel()
        self.s_x, self.s_u = s_x[rows], s_u[rows].reshape(n, 3, 3 * n)
        self.triu = np.triu_indices(3 * n)
        order = np.lexsort((self.triu[0], self.triu[1]))  # CSC: column by column
        self.triu = (self.triu[0][order], self.triu[1][order])
        pattern = sp.csc_matrix(np.triu(np.ones((3 * n, 3 * n))))  # dense upper triangle
        self.solver = osqp.OSQP()
        self.solver.setup(
            pattern, np.zeros(3 * n), sp.eye(3 * n, format="csc"),
            np.tile(reference.lower, n), np.tile(reference.upper, n), **solver_settings(reference.config),
        )

    def solve(self, state: np.ndarray, k: int) -> tuple[np.ndarray, bool]:
        """First planned acceleration and whether OSQP solved."""
        mean, precision = self.reference.tracking_window(k)
        zeta0 = np.concatenate([np.zeros(3), state[3:6]])
        weighted = precision @ self.s_u  # (N, 3, 3N): Sigma_j^-1 S_j
        flat = self.s_u.reshape(-1, self.s_u.shape[2])
        hessian = flat.T @ weighted.reshape(flat.shape)  # sum_j S_j^T Sigma_j^-1 S_j, one GEMM
        hessian = 2.0 * (hessian + self.reference.config.rho * np.eye(len(hessian)))
        error = (self.s_x @ zeta0).reshape(-1, 3) - (mean - state[:3])
        q = 2.0 * np.einsum("jai,ja->i", weighted, error)
        self.solver.update(q=q, Px=hessian[self.triu])
        result = self.solver.solve(raise_error=False)  # warm: from the last tick's solution
        plan = result.x.reshape(-1, 3)
        attitude_from_accel(plan[:1], state[8:9], VEHICLE)  # the same U^-1 work as Mpc.solve
        return plan[0], result.info.status in ACCEPTED_STATUSES


def timed(solve, state: np.ndarray, k: int):
    """(result, wall ms, CPU ms of this thread): CPU time leaves out waiting for a busy core."""
    wall, cpu = time.perf_counter(), time.thread_time()
    result = solve(state, k)
    return result, 1e3 * (time.perf_counter() - wall), 1e3 * (time.thread_time() - cpu)


def fly(case: str, compare: bool) -> dict:
    """One closed loop over the case's whole trajectory: per-tick times (ms) and what the QP did."""
    mean, cov, yaw = tracking_case() if case == "tracking" else saturated_case()
    mpc = Mpc(VEHICLE, mean, cov, yaw=yaw, config=MpcConfig())
    condensed = CondensedMpc(mpc) if compare else None
    record = {key: [] for key in ("wall", "cpu", "condensed_wall", "condensed_cpu", "iterations", "on_box")}
    fallbacks, condensed_failures, gaps = Counter(), 0, []

    def assist(k: int, x: np.ndarray) -> np.ndarray:
        nonlocal condensed_failures
        result, wall, cpu = timed(mpc.solve, x[0], k)
        record["wall"].append(wall)
        record["cpu"].append(cpu)
        record["iterations"].append(result.iterations)
        record["on_box"].append(np.mean(np.isclose(result.plan, mpc.lower, atol=1e-3) | np.isclose(result.plan, mpc.upper, atol=1e-3)))
        fallbacks[result.status] += not result.ok
        if condensed is not None:
            (accel, ok), wall, cpu = timed(condensed.solve, x[0], k)
            record["condensed_wall"].append(wall)
            record["condensed_cpu"].append(cpu)
            condensed_failures += not ok
            if ok and result.ok:
                gaps.append(float(np.abs(accel - result.accel).max()))
        return result.command[None]

    start = hover_state()
    start[0, :3] = mean[0]
    rollout(start, assist, len(mean), VEHICLE)
    run = {key: np.array(values) for key, values in record.items()}
    run.update(ticks=len(mean), fallbacks=+fallbacks, condensed_failures=condensed_failures, gaps=np.array(gaps))
    return run


def p50_p99(times: np.ndarray) -> tuple[float, float]:
    return float(np.percentile(times, 50)), float(np.percentile(times, 99))


def report(case: str, runs: list[dict], compare: bool) -> None:
    target = TARGET_MS[case]
    best = min(runs, key=lambda r: p50_p99(r["cpu"])[1])
    its = best["iterations"]
    print(
        f"{case}: {best['ticks']} ticks, {100 * best['on_box'].mean():.0f}% of planned accelerations on the box, "
        f"OSQP iterations p50 {np.percentile(its, 50):.0f} p99 {np.percentile(its, 99):.0f} max {its.max()}, "
        f"fallbacks: {dict(best['fallbacks']) or 'none'}"
    )
    for clock in ("cpu", "wall"):
        p50, p99 = p50_p99(best[clock])
        spread = [p50_p99(r[clock])[1] for r in runs]
        print(
            f"  sparse    {clock:4s} p50 {p50:.3f} ms  p99 {p99:.3f} ms  target p99 < {target:g} ms: "
            f"{'met' if p99 < target else 'MISSED'}   (p99 over {len(runs)} runs: {min(spread):.3f}-{max(spread):.3f} ms)"
        )
    preempted = np.mean(best["wall"] - best["cpu"] > 1.0)
    print(f"  {100 * preempted:.1f}% of solves waited > 1 ms for the core (wall - cpu): other processes' load")
    if compare:
        for clock in ("cpu", "wall"):
            c50, c99 = p50_p99(best[f"condensed_{clock}"])
            p50, p99 = p50_p99(best[clock])
            print(f"  condensed {clock:4s} p50 {c50:.3f} ms  p99 {c99:.3f} ms  (sparse {c50 / p50:.1f}x faster at p50, {c99 / p99:.1f}x at p99)")
        gaps = best["gaps"]
        print(
            f"  condensed: {best['condensed_failures']} ticks not solved; where both solved, |U_0 difference| "
            f"p99 {np.percentile(gaps, 99):.1e} max {gaps.max():.1e} m/s^2 (OSQP eps {MpcConfig().eps_rel:g})"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="closed-loop runs per case; the best is reported with the spread")
    parser.add_argument("--compare", action="store_true", help="also time the condensed form at the same states")
    args = parser.parse_args()
    print(f"osqp {osqp.__version__}, one thread; cpu = this thread's CPU time per solve, wall = elapsed (includes preemption)")
    for case in ("tracking", "saturated"):
        runs = [fly(case, args.compare) for _ in tqdm(range(args.repeats), desc=case, leave=False)]
        report(case, runs, args.compare)


if __name__ == "__main__":
    with Figures("mpc"):
        main()
