"""Figures of the skill-model training: loss curves and the classifier's confusion matrix (files only)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from copilot.conventions import SUBSKILLS  # noqa: E402

__all__ = ["plot_losses", "plot_confusion"]


def plot_losses(path: Path, title: str, rows: list[dict]) -> Path:
    """Every ``losses/...`` column against the epoch, log scale, one panel."""
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for name in dict.fromkeys(k for row in rows for k in row if k.startswith("losses/")):
        points = [(row["epoch"], row[name]) for row in rows if name in row]
        ax.plot(*zip(*points), label=name.removeprefix("losses/"))
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_confusion(path: Path, matrices: dict[str, np.ndarray]) -> Path:
    """Row-normalised confusion matrices (true rows, predicted columns), one panel per title."""
    fig, axes = plt.subplots(1, len(matrices), figsize=(4.2 * len(matrices), 4.0), squeeze=False)
    for ax, (title, counts) in zip(axes[0], matrices.items()):
        share = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
        ax.imshow(share, vmin=0.0, vmax=1.0, cmap="Blues")
        for i, j in np.ndindex(share.shape):
            ax.text(j, i, f"{100 * share[i, j]:.0f}", ha="center", va="center", fontsize=8,
                    color="white" if share[i, j] > 0.5 else "black")
        ax.set_xticks(range(len(SUBSKILLS)), SUBSKILLS, rotation=45, ha="right", fontsize=8)
        ax.set_yticks(range(len(SUBSKILLS)), SUBSKILLS, fontsize=8)
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
