"""Where a pilot's weakness shows: command noise per sub-skill and channel, and tracking error.

``copilot data plot-pilots`` draws it and ``tests/test_pilots.py`` checks it: for each uneven
profile the control noise and the tracking error must be highest in its weak sub-skills'
channels. Command noise is the RMS of what the pilot sent minus what the noise-free,
undelayed expert tracker would have sent from the same observed state, so it holds the hand
noise, the reaction delay and the soft correction together, as an observer would see them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from copilot.conventions import SUBSKILLS
from sim.pilots import CHANNELS, PilotProfile, tracking_command
from sim.tasks import get_task
from trainer.datasets import fly

__all__ = ["Signature", "measure", "plot_pilots"]


@dataclass(frozen=True)
class Signature:
    """Per profile: command noise (sub-skill, channel) in NOISE_UNIT-free SI units and RMSE per sub-skill, m."""

    profiles: tuple[PilotProfile, ...]
    command_noise: np.ndarray  # (P, sub-skill, channel) RMS deviation from the expert tracker
    rmse: np.ndarray  # (P, sub-skill) position RMSE, mean over runs

    def relative_noise(self, baseline: int = 0) -> np.ndarray:
        """Command noise as a multiple of profile ``baseline``'s (an expert, say)."""
        return self.command_noise / self.command_noise[baseline]


def measure(profiles: Sequence[PilotProfile], tasks: Sequence[str] = ("A", "B", "C"),
            repeats: int = 3, seed: int = 0) -> Signature:
    """Fly every profile ``repeats`` times on each task and pool the ticks of each sub-skill."""
    P, S, C = len(profiles), len(SUBSKILLS), len(CHANNELS)
    squared, ticks = np.zeros((P, S, C)), np.zeros((P, S))
    rmse_sum, rmse_count = np.zeros((P, S)), np.zeros((P, S))
    owner = np.repeat(np.arange(P), repeats)
    for t, name in enumerate(tasks):
        task = get_task(name)
        flight = fly([p for p in profiles for _ in range(repeats)], np.tile(np.arange(repeats), P), task,
                     np.random.default_rng([seed, t]))
        for s in range(S):
            ks = np.flatnonzero(task.subskill == s)
            if not ks.size:
                continue
            deviation = np.stack([flight.controls[:, k] - tracking_command(flight.states[:, k], task, k) for k in ks], 1)
            np.add.at(squared[:, s], owner, (deviation**2).sum(axis=1))
            np.add.at(ticks[:, s], owner, ks.size)
            error = np.linalg.norm(flight.states[:, ks, :3] - task.position[ks], axis=2)
            np.add.at(rmse_sum[:, s], owner, np.sqrt((error**2).mean(axis=1)))
            np.add.at(rmse_count[:, s], owner, 1)
    return Signature(tuple(profiles), np.sqrt(squared / ticks[:, :, None]), rmse_sum / rmse_count)


def plot_pilots(path: str | Path, signature: Signature, baseline_name: str) -> Path:
    """One row per profile (after the baseline): command noise over the baseline's, and RMSE."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    relative = signature.relative_noise(0)
    rows = signature.profiles[1:]
    fig, axes = plt.subplots(len(rows), 2, figsize=(11, 2.8 * len(rows)), squeeze=False)
    for row, (profile, (left, right)) in enumerate(zip(rows, axes), start=1):
        weak = set(profile.weak_subskills)
        image = left.imshow(np.log10(relative[row]).T, cmap="magma", vmin=0, vmax=1.3, aspect="auto")
        left.set_xticks(range(len(SUBSKILLS)), [s + (" *" if s in weak else "") for s in SUBSKILLS], fontsize=7, rotation=15)
        left.set_yticks(range(len(CHANNELS)), CHANNELS, fontsize=8)
        for s in range(len(SUBSKILLS)):
            for c in range(len(CHANNELS)):
                left.text(s, c, f"{relative[row, s, c]:.1f}", ha="center", va="center", fontsize=7,
                          color="white" if relative[row, s, c] < 6 else "black")
        left.set_title(f"{profile.name}: command noise / {baseline_name}'s (* weak)", fontsize=9)
        fig.colorbar(image, ax=left, label="log10 ratio")
        colours = ["tab:red" if s in weak else "tab:gray" for s in SUBSKILLS]
        right.bar(range(len(SUBSKILLS)), signature.rmse[row], color=colours)
        right.bar(range(len(SUBSKILLS)), signature.rmse[0], color="none", edgecolor="black", label=baseline_name)
        right.set_xticks(range(len(SUBSKILLS)), SUBSKILLS, fontsize=7, rotation=15)
        right.set_ylabel("position RMSE, m")
        right.set_title(f"{profile.name}: tracking error per sub-skill (red: weak)", fontsize=9)
        right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
