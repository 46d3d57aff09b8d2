"""Figure of the HSMM labels: one run per task over time, background coloured by named label
(like the background of paper Fig. 4), with the designed segments as a strip above."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.patches import Patch

from sim.tasks import SUBSKILLS
from trainer.datasets import STATE_COLUMNS, Run
from trainer.plots import SUBSKILL_COLOURS, plt  # plots chose the file-only backend


def _segments(labels: np.ndarray):
    """(start, stop, label) of every run of equal labels."""
    edges = np.flatnonzero(np.diff(labels)) + 1
    starts = np.append(0, edges)
    stops = np.append(edges, len(labels))
    return zip(starts, stops, labels[starts])


def _shade(ax, time: np.ndarray, labels: np.ndarray, alpha: float) -> None:
    dt = time[1] - time[0] if len(time) > 1 else 0.02
    for start, stop, k in _segments(labels):
        ax.axvspan(time[start], time[stop - 1] + dt, color=SUBSKILL_COLOURS[SUBSKILLS[k]],
                   alpha=alpha, lw=0)


def plot_labels(path: str | Path, examples: Sequence[tuple[Run, np.ndarray]]) -> Path:
    """Save the figure of ``(run, per-frame sub-skill index)`` pairs, one row each."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2 * len(examples), 1, figsize=(13, 2.6 * len(examples)), squeeze=False,
                             gridspec_kw={"height_ratios": [0.18, 1] * len(examples)})
    for row, (run, labels) in enumerate(examples):
        strip, ax = axes[2 * row, 0], axes[2 * row + 1, 0]
        _shade(strip, run.time, run.designed_subskill, alpha=0.9)
        strip.set_yticks([])
        strip.set_xticks([])
        strip.set_xlim(run.time[0], run.time[-1])
        strip.set_ylabel("designed", rotation=0, ha="right", va="center", fontsize=8)
        _shade(ax, run.time, labels, alpha=0.35)
        v = run.state[:, [STATE_COLUMNS.index(c) for c in ("vn", "ve", "vd")]]
        ax.plot(run.time, np.hypot(v[:, 0], v[:, 1]), color="k", lw=1, label="horizontal speed, m/s")
        ax.plot(run.time, -v[:, 2], color="tab:green", lw=1, label="climb rate, m/s")
        ax.plot(run.time, run.state[:, STATE_COLUMNS.index("r")], color="tab:purple", lw=1,
                label="yaw rate, rad/s")
        ax.set_xlim(run.time[0], run.time[-1])
        ax.set_ylabel(f"task {run.task}\n{run.pilot}")
        if row == 0:
            ax.legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1, 0].set_xlabel("time, s")
    handles = [Patch(color=SUBSKILL_COLOURS[s], label=s) for s in SUBSKILLS]
    fig.suptitle("HSMM labels (background) against the designed segments (strips)", y=0.995, fontsize=10)
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.975), ncol=len(SUBSKILLS),
               frameon=False, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.945))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
