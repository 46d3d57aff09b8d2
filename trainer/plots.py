"""Figures of the offline pipeline (matplotlib, Agg backend: files only, no display)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from copilot.conventions import SUBSKILL_COLOURS  # noqa: E402
from sim.tasks import all_tasks  # noqa: E402

__all__ = ["SUBSKILL_COLOURS", "plot_tasks"]

# Sub-skills that stay in place, drawn as markers (turns larger, on top of the hovers around them).
STATIONARY = {"hover": 1, "turn": 3}
MARKERS = {"hover": "o", "turn": "D"}


def plot_tasks(path: str | Path) -> Path:
    """Paper Fig. 2: tasks A-C in 3D (north, east, altitude), coloured by designed sub-skill.

    The start is a green dot, the end a red cross; hover (dot) and turn (diamond) segments,
    which stay in place, show as markers.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tasks = all_tasks()
    fig = plt.figure(figsize=(5.0 * len(tasks), 5.0))
    for column, task in enumerate(tasks, start=1):
        ax = fig.add_subplot(1, len(tasks), column, projection="3d")
        north, east, altitude = task.position[:, 0], task.position[:, 1], -task.position[:, 2]
        for segment in sorted(task.segments, key=lambda s: STATIONARY.get(s.subskill, 0)):
            colour = SUBSKILL_COLOURS[segment.subskill]
            if segment.subskill in STATIONARY:
                k = segment.start
                ax.scatter(north[k], east[k], altitude[k], color=colour, marker=MARKERS[segment.subskill],
                           s=24 * STATIONARY[segment.subskill], depthshade=False)
            else:
                sl = slice(segment.start, segment.stop + 1)  # overlap one tick so the line is unbroken
                ax.plot(north[sl], east[sl], altitude[sl], color=colour, linewidth=2.0)
        ax.scatter(north[0], east[0], altitude[0], color="green", s=60, depthshade=False)
        ax.scatter(north[-1], east[-1], altitude[-1], color="red", marker="x", s=80, depthshade=False)
        ax.set_title(f"({'abc'[column - 1]}) Trajectory {task.name}: {task.title}, {task.duration:.0f} s")
        ax.set_xlabel("north, m")
        ax.set_ylabel("east, m")
        ax.set_zlabel("altitude, m")
        span = np.ptp(task.position, axis=0).max() / 2
        centre = (task.position.max(axis=0) + task.position.min(axis=0)) / 2
        ax.set_xlim(centre[0] - span, centre[0] + span)
        ax.set_ylim(centre[1] - span, centre[1] + span)
        ax.set_zlim(0.0, altitude.max() + 1.0)
    handles = [
        plt.Line2D([], [], color=c, label=s, **({"marker": MARKERS[s], "linestyle": ""} if s in MARKERS else {"linewidth": 3}))
        for s, c in SUBSKILL_COLOURS.items()
    ]
    handles += [
        plt.Line2D([], [], color="green", marker="o", linestyle="", label="start"),
        plt.Line2D([], [], color="red", marker="x", linestyle="", label="end"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
