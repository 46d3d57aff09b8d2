"""The one closed loop: a controller sees the state at each tick and the simulator flies its command.

Datasets (the synthetic pilots alone), the evaluation (pilots blended with the co-pilot's
decision core), the MPC's tests and benches all fly through :func:`rollout`, batched over
vehicles: at tick ``k`` the controller gets ``k`` and the states ``x_k`` (N, 12) and returns
the commands ``u_k`` (N, 4) that :func:`sim.dynamics.step` then applies for one tick.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim.dynamics import DT, MultirotorParams, hover_state, step
from sim.tasks import Task

__all__ = ["Controller", "Trace", "rollout", "start_state"]

Controller = Callable[[int, np.ndarray], np.ndarray]
"""``controller(k, x)``: the commands (N, 4) for tick ``k`` given the states (N, 12)."""


@dataclass(frozen=True)
class Trace:
    """What was flown: per vehicle (N) and tick (T)."""

    states: np.ndarray  # (N, T, 12) state at each tick, before its command
    controls: np.ndarray  # (N, T, 4) command applied at each tick


def start_state(task: Task, n: int = 1) -> np.ndarray:
    """``n`` vehicles at rest at the task's start pose."""
    x = hover_state(n, yaw=task.yaw[0])
    x[:, 0:3] = task.position[0]
    return x


def rollout(x0: np.ndarray, controller: Controller, ticks: int, params: MultirotorParams = MultirotorParams(),
            progress=None) -> Trace:
    """Fly ``ticks`` ticks from states ``x0`` (N, 12); ``progress`` (a tqdm bar) counts ticks."""
    x = np.array(x0, dtype=float, ndmin=2)
    states = np.empty((x.shape[0], ticks, x.shape[1]))
    controls = np.empty((x.shape[0], ticks, 4))
    for k in range(ticks):
        u = controller(k, x)
        states[:, k], controls[:, k] = x, u
        x = step(x, u, DT, params)
        if progress is not None and k % 100 == 99:
            progress.update(100)
    if progress is not None:
        progress.update(ticks % 100)
    return Trace(states, controls)
