"""Steps per second of the batched dynamics, and the CPU share of one vehicle at 50 Hz.

Targets: >= 1e6 vehicle-steps/s batched on one core; the single-vehicle step
cheap enough that a 50 Hz vehicle endpoint uses < 5% of a core.

    .venv/bin/python bench/sim_step.py
"""

import time

import numpy as np

from figures import Figures
from sim.dynamics import DT, MultirotorParams, hover_state, step

PARAMS = MultirotorParams()


def steps_per_second(n: int, seconds: float = 2.0) -> float:
    rng = np.random.default_rng(0)
    x = hover_state(n, altitude=20.0)
    u = np.column_stack([
        rng.normal(scale=0.2, size=n), rng.normal(scale=0.2, size=n),
        rng.normal(scale=0.5, size=n), np.full(n, PARAMS.hover_thrust),
    ])
    for _ in range(10):  # warm-up
        x = step(x, u, DT, PARAMS)
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        for _ in range(20):
            x = step(x, u, DT, PARAMS)
        count += 20
    return count / elapsed


def main() -> None:
    single = steps_per_second(1)
    batched = steps_per_second(1000)
    print(f"N=1     {single:12,.0f} steps/s   {1e6 / single:8.1f} us/step")
    print(f"N=1000  {batched:12,.0f} steps/s   {batched * 1000:14,.0f} vehicle-steps/s  (target >= 1,000,000)")
    print(f"one vehicle at 50 Hz uses {100 * 50 / single:.2f}% of a core for dynamics (target < 5%)")
    print(f"batched speed-up per vehicle vs N=1: {batched * 1000 / single:.0f}x")


if __name__ == "__main__":
    with Figures("sim_step"):
        main()
