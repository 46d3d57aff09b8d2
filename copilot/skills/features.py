"""What the skill models read: feature names, the tracking error, normalisation statistics.

Pure numpy, shared by the trainer (which fits the statistics) and the bundle (which applies
them), so the online service normalises exactly as training did.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from copilot.rotations import wrap_angle

__all__ = ["FEATURE_NAMES", "ERROR_NAMES", "Normaliser", "tracking_error"]

FEATURE_NAMES = (
    "pn", "pe", "pd", "vn", "ve", "vd", "roll", "pitch", "yaw", "p", "q", "r",
    "roll_cmd", "pitch_cmd", "yaw_rate_cmd", "thrust",
)
"""``[x, u]`` in order (thrust in N); the dataset columns of the same names (a test checks)."""

ERROR_NAMES = ("err_pn", "err_pe", "err_pd", "err_vn", "err_ve", "err_vd", "err_yaw")
"""The reference-aware discriminator's extra inputs: ``x`` minus the task reference."""


def tracking_error(state: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``[p - ref_p, v - ref_v, wrap(yaw - ref_yaw)]``, (..., 7), from state (..., 12) and reference (..., 7)."""
    state, reference = np.asarray(state, dtype=float), np.asarray(reference, dtype=float)
    return np.concatenate(
        [state[..., 0:6] - reference[..., 0:6], wrap_angle(state[..., 8:9] - reference[..., 6:7])], axis=-1)


@dataclass(frozen=True)
class Normaliser:
    """``(v - mean) / std`` per column, with the training data's statistics."""

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self):
        if self.mean.shape != self.std.shape or self.mean.ndim != 1:
            raise ValueError(f"mean and std must be equal 1-d shapes; got {self.mean.shape}, {self.std.shape}")
        if not (np.all(np.isfinite(self.mean)) and np.all(self.std > 0)):
            raise ValueError("normalisation statistics must be finite with std > 0")

    @classmethod
    def fit(cls, values: np.ndarray, floor: float = 1e-6) -> Normaliser:
        """Statistics of (N, D) values; a constant column gets std ``floor`` (it then reads 0)."""
        values = np.asarray(values, dtype=np.float64)
        return cls(values.mean(axis=0), np.maximum(values.std(axis=0), floor))

    def __call__(self, values: np.ndarray) -> np.ndarray:
        return ((np.asarray(values, dtype=np.float64) - self.mean) / self.std).astype(np.float32)

    def as_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict, size: int) -> Normaliser:
        mean, std = np.asarray(d["mean"], dtype=np.float64), np.asarray(d["std"], dtype=np.float64)
        if mean.shape != (size,) or std.shape != (size,):
            raise ValueError(f"normalisation statistics must have {size} entries; got {mean.shape}, {std.shape}")
        return cls(mean, std)
