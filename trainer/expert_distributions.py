"""The MPC's expert distribution per task (paper II.E): position mean and covariance per tick.

Every run of a task has the task's length and starts on its first tick, so tick k of every
expert run is the same moment of the reference: the distribution at k is over the runs. The
covariance's eigenvalues are clipped to the MPC's ``[sigma_min, sigma_max]`` (the same clip
``copilot.assist.mpc.regularised_precision`` applies), so the stored Sigma is the one it tracks.
The heading is the circular mean of the runs' yaw. The plan is the runs' designed sub-skill per
tick, which every run of a task shares (``md-sc-plan`` conditions on it).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from copilot.assist.mpc import MpcConfig
from copilot.skills.bundle import ExpertDistribution
from trainer.skill_data import LabelledRun

__all__ = ["expert_distributions", "clip_eigenvalues"]


def clip_eigenvalues(cov: np.ndarray, low: float, high: float) -> np.ndarray:
    """Symmetrised (..., 3, 3) covariances with eigenvalues clipped to [low, high]."""
    values, vectors = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
    return (vectors * np.clip(values, low, high)[..., None, :]) @ np.swapaxes(vectors, -1, -2)


def expert_distributions(runs: Sequence[LabelledRun], config: MpcConfig = MpcConfig()) -> dict[str, ExpertDistribution]:
    """Per task of the expert ``runs``: mean (T, 3), clipped covariance (T, 3, 3), mean yaw (T,) and plan (T,)."""
    result = {}
    for task in sorted({r.task for r in runs}):
        mine = [r for r in runs if r.task == task]
        if len({len(r.xu) for r in mine}) != 1:
            raise ValueError(f"expert runs of task {task} differ in length; cannot align them per tick")
        position = np.stack([r.xu[:, 0:3] for r in mine]).astype(np.float64)  # (R, T, 3)
        yaw = np.stack([r.xu[:, 8] for r in mine]).astype(np.float64)  # (R, T)
        designed = np.stack([r.designed for r in mine])  # (R, T)
        if np.any(designed != designed[0]):
            raise ValueError(f"expert runs of task {task} differ in their designed sub-skills; no single plan")
        mean = position.mean(axis=0)
        offset = position - mean
        cov = np.einsum("rti,rtj->tij", offset, offset) / max(len(mine) - 1, 1)
        result[task] = ExpertDistribution(
            mean, clip_eigenvalues(cov, config.sigma_min, config.sigma_max),
            np.arctan2(np.sin(yaw).mean(axis=0), np.cos(yaw).mean(axis=0)), designed[0].astype(np.int8))
    return result
