"""The evaluation's figures: paper Fig. 3 and Fig. 4, and where MD-SC's assistance went."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from copilot.conventions import DT, SUBSKILLS  # noqa: E402
from sim.tasks import get_task  # noqa: E402
from trainer.eval_campaign import RunRecord  # noqa: E402
from trainer.eval_report import Progression, Summary  # noqa: E402
from trainer.plots import SUBSKILL_COLOURS  # noqa: E402

__all__ = ["plot_progression", "plot_online_run", "plot_assistance_by_profile", "plot_error_vs_assistance"]


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_progression(path: Path, panels: Sequence[Progression]) -> Path:
    """Paper Fig. 3: per task, NSC RMSE (blue, solid) and MD-SC assistance (orange, dashed) by level."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.0 * len(panels), 3.8), squeeze=False)
    for ax, p in zip(axes[0], panels):
        ax.errorbar(p.levels, p.rmse, p.rmse_std, color="tab:blue", marker="o", capsize=3, label="RMSE, no correction")
        ax.set_xlabel("proficiency level")
        ax.set_ylabel("trajectory RMSE, m", color="tab:blue")
        twin = ax.twinx()
        twin.errorbar(p.levels, p.assistance, p.assistance_std, color="tab:orange", linestyle="--", marker="s",
                      capsize=3, label="assistance 1 - alpha")
        twin.set_ylim(-0.02, 1.0)
        twin.set_ylabel("assistance level", color="tab:orange")
        ax.set_title(f"Trajectory {p.task}: Spearman(assistance, level) = {p.spearman:+.2f}", fontsize=10)
        ax.set_xticks(p.levels)
    return _save(fig, path)


def _segments(ax, task) -> None:
    for segment in task.segments:
        ax.axvspan(segment.start * DT, segment.stop * DT, color=SUBSKILL_COLOURS[segment.subskill], alpha=0.15, lw=0)


def plot_online_run(path: Path, runs: dict[str, RunRecord]) -> Path:
    """Paper Fig. 4: (a) score over time, (b) assistance over time, per variant; designed segments behind."""
    first = next(iter(runs.values()))
    task = get_task(first.job.task)
    t = np.arange(len(task)) * DT
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(12, 6), sharex=True)
    for ax in (top, bottom):
        _segments(ax, task)
    for variant, record in runs.items():
        top.plot(t, record.score, label=variant, linewidth=1.2)
        bottom.plot(t, 1.0 - record.alpha, label=variant, linewidth=1.2)
    for threshold in (0.3, 0.7):
        top.axhline(threshold, color="gray", linestyle=":", linewidth=0.8)
    top.set_ylim(-0.02, 1.02)
    top.set_ylabel("score")
    top.set_title(f"(a) Score over time: trajectory {task.name}, {first.job.profile.name}, run {first.job.run + 1}")
    bottom.set_ylim(-0.02, 1.0)
    bottom.set_ylabel("assistance 1 - alpha")
    bottom.set_xlabel("time, s")
    bottom.set_title("(b) Assistance level over time")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c, alpha=0.3, label=s) for s, c in SUBSKILL_COLOURS.items()]
    top.legend(loc="upper right", fontsize=8)
    bottom.legend(handles=handles + bottom.get_legend_handles_labels()[0], fontsize=7, ncol=4, loc="upper right")
    return _save(fig, path)


def plot_assistance_by_profile(path: Path, summaries: Sequence[Summary], weak: dict[str, Sequence[str]],
                               variant: str = "md-sc") -> Path:
    """Per uneven profile, mean assistance in each sub-skill (weak ones hatched)."""
    profiles = list(weak)
    fig, ax = plt.subplots(figsize=(9, 3.6))
    width = 0.8 / len(profiles)
    for i, profile in enumerate(profiles):
        mine = [s for s in summaries if s.profile == profile and s.variant == variant]
        values = [np.mean(v) if (v := [s.assistance_by[k] for s in mine if k in s.assistance_by]) else 0.0
                  for k in SUBSKILLS]
        bars = ax.bar(np.arange(len(SUBSKILLS)) + i * width, values, width, label=profile)
        for bar, k in zip(bars, SUBSKILLS):
            if k in weak[profile]:
                bar.set_hatch("///")
                bar.set_edgecolor("black")
    ax.set_xticks(np.arange(len(SUBSKILLS)) + 0.4 - width / 2, SUBSKILLS)
    ax.set_ylabel(f"{variant} assistance 1 - alpha")
    ax.set_title("Where the assistance went (hatched: the profile's weak sub-skills)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_error_vs_assistance(path: Path, summaries: Sequence[Summary], variants: Sequence[str]) -> Path:
    """Per run and sub-skill: error reduction against NSC over assistance, one colour per variant."""
    nsc = {(s.profile, s.task, s.run): s for s in summaries if s.variant == "nsc"}
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for variant in variants:
        points = [(s.assistance_by[k], 100 * (1 - s.rmse_by[k] / nsc[(s.profile, s.task, s.run)].rmse_by[k]))
                  for s in summaries if s.variant == variant and (s.profile, s.task, s.run) in nsc
                  for k in s.rmse_by]
        if points:
            a, r = np.array(points).T
            ax.scatter(a, r, s=10, alpha=0.5, label=variant)
    ax.axhline(0, color="gray", linewidth=0.8)
    ax.set_xlabel("assistance 1 - alpha in the sub-skill (run mean)")
    ax.set_ylabel("error reduction against NSC, %")
    ax.set_title("Is the gain more than more assistance?")
    ax.legend(fontsize=8)
    return _save(fig, path)
