"""Paired statistics and targeting metrics: whether one variant really differs from another, and where
the assistance goes.

Every variant of a run meets the same hand (:mod:`trainer.eval_campaign`), so two variants are
compared on the same runs: per sub-skill, the per-run differences ``a - b`` in error (the run's
RMSE over that sub-skill's ticks) and in assistance (its mean ``1 - alpha`` there). Their mean
gets a 95% bootstrap confidence interval that resamples runs, never ticks (ticks of one run are
not independent), with a fixed seed so a report is reproducible, and a Wilcoxon signed-rank
p-value. A difference is stated only where its interval excludes 0.

The targeting metrics take "weak" from the profile (:attr:`sim.pilots.PilotProfile.weak_subskills`),
never from the models:

* mean assistance over the ticks of the weak and of the strong sub-skills;
* needless assistance: the share of all assistance given in sub-skills whose NSC error (the same
  pilot, seeds and runs without correction) is already expert-level, that is no worse than the
  worst expert pilot's mean NSC error there;
* missed need: the share of weak-sub-skill ticks flown at full authority (alpha 1).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import wilcoxon

from copilot.conventions import SUBSKILLS
from sim.tasks import get_task
from trainer.eval_campaign import RunRecord
from trainer.eval_report import Summary

__all__ = [
    "BOOTSTRAP_SEED",
    "RESAMPLES",
    "Paired",
    "Targeting",
    "compare",
    "expert_levels",
    "format_paired",
    "format_targeting",
    "paired",
    "stated_differences",
    "targeting",
]

BOOTSTRAP_SEED = 0
RESAMPLES = 10_000


@dataclass(frozen=True)
class Paired:
    """The mean of per-run differences ``a - b`` with its 95% bootstrap interval and Wilcoxon p-value."""

    mean: float
    low: float
    high: float
    p: float
    runs: int

    @property
    def clear(self) -> bool:
        """The interval excludes 0: the report may state this difference."""
        return self.low > 0.0 or self.high < 0.0

    def __str__(self) -> str:
        return f"{self.mean:+.2f} [{self.low:+.2f}, {self.high:+.2f}]"


def paired(differences: Sequence[float], resamples: int = RESAMPLES, seed: int = BOOTSTRAP_SEED) -> Paired:
    """Bootstrap (percentile, over runs) and Wilcoxon signed-rank test of per-run differences.

    Fewer than two runs give no interval (NaN), so nothing is stated from one run.
    """
    d = np.asarray(differences, dtype=float)
    if len(d) < 2:
        mean = float(d.mean()) if len(d) else float("nan")
        return Paired(mean, float("nan"), float("nan"), float("nan"), len(d))
    means = d[np.random.default_rng(seed).integers(0, len(d), (resamples, len(d)))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    p = 1.0 if not d.any() else float(wilcoxon(d).pvalue)
    return Paired(float(d.mean()), float(low), float(high), p, len(d))


def _run_key(s: Summary) -> tuple:
    return s.scenario, s.profile, s.task, s.run


def compare(summaries: Iterable[Summary], a: str, b: str) -> dict[str, tuple[Paired, Paired]]:
    """Per sub-skill flown by both: (error, assistance) of variant ``a`` minus ``b`` on the same runs."""
    by_variant: dict[str, dict[tuple, Summary]] = {a: {}, b: {}}
    for s in summaries:
        if s.variant in by_variant:
            by_variant[s.variant][_run_key(s)] = s
    common = [k for k in by_variant[a] if k in by_variant[b]]
    table = {}
    for subskill in SUBSKILLS:
        runs = [(by_variant[a][k], by_variant[b][k]) for k in common if subskill in by_variant[a][k].rmse_by]
        if runs:
            table[subskill] = (paired([x.rmse_by[subskill] - y.rmse_by[subskill] for x, y in runs]),
                               paired([x.assistance_by[subskill] - y.assistance_by[subskill] for x, y in runs]))
    return table


def _comparisons(variants: Sequence[str], baselines: Sequence[str]) -> list[tuple[str, str]]:
    """Every variant minus each baseline present, each unordered pair once (the first baseline's way round)."""
    pairs: list[tuple[str, str]] = []
    for base in (b for b in baselines if b in variants):
        pairs += [(v, base) for v in variants if v != base and (base, v) not in pairs]
    return pairs


def format_paired(summaries: Sequence[Summary], variants: Sequence[str],
                  baselines: Sequence[str] = ("sd-sc", "md-sc")) -> str:
    """Markdown: per comparison and sub-skill, the paired differences with 95% CIs and p-values."""
    lines = ["| comparison | sub-skill | runs | error diff, m [95% CI] | p | assistance diff [95% CI] | p |",
             "|---|---|---|---|---|---|---|"]
    for a, b in _comparisons(variants, baselines):
        for subskill, (error, assistance) in compare(summaries, a, b).items():
            lines.append(f"| {a} - {b} | {subskill} | {error.runs} | {_marked(error)} | {error.p:.3f} "
                         f"| {_marked(assistance)} | {assistance.p:.3f} |")
    return "\n".join(lines)


def _marked(p: Paired) -> str:
    return f"**{p}**" if p.clear else str(p)


def stated_differences(table: dict[str, tuple[Paired, Paired]], a: str, b: str) -> str:
    """A sentence on ``a`` against ``b`` that names only differences whose CI excludes 0."""
    said, unclear = [], []
    for subskill, (error, assistance) in table.items():
        parts = []
        if error.clear:
            parts.append(f"{'lower' if error.mean < 0 else 'higher'} error ({error} m)")
        if assistance.clear:
            parts.append(f"{'less' if assistance.mean < 0 else 'more'} assistance ({assistance})")
        (said if parts else unclear).append(f"{subskill}: " + " and ".join(parts) if parts else subskill)
    text = f"{a} against {b} on the same runs (95% bootstrap CI over runs): "
    text += "; ".join(said) + "." if said else "no difference whose CI excludes 0."
    if said and unclear:
        text += f" No clear difference in {', '.join(unclear)}."
    return text


def expert_levels(summaries: Iterable[Summary]) -> dict[str, float]:
    """Per sub-skill, the worst expert pilot's mean NSC error: at or under it a sub-skill is expert-level."""
    per: dict[tuple[str, str], list[float]] = {}
    for s in summaries:
        if s.variant == "nsc":
            for subskill, rmse in s.rmse_by.items():
                per.setdefault((subskill, s.profile), []).append(rmse)
    levels: dict[str, float] = {}
    for (subskill, _), values in per.items():
        levels[subskill] = max(levels.get(subskill, -np.inf), float(np.mean(values)))
    return levels


@dataclass(frozen=True)
class Targeting:
    """Where one variant's assistance went for one pilot (module docstring); NaN where undefined."""

    weak: float  # mean 1 - alpha over weak-sub-skill ticks
    strong: float  # ... over the other ticks
    needless: float  # share of all assistance given in expert-level sub-skills
    missed: float  # share of weak-sub-skill ticks at alpha 1
    expert_level: tuple[str, ...]  # the sub-skills the pilot already flies at expert level without correction


def targeting(records: Sequence[RunRecord], summaries: Sequence[Summary], variant: str, profile: str,
              levels: dict[str, float]) -> Targeting:
    """Targeting of ``variant`` for ``profile``; ``levels`` from :func:`expert_levels`."""
    mine = [r for r in records if r.variant == variant and r.job.profile.name == profile]
    if not mine:
        raise ValueError(f"no runs of {variant} for {profile}")
    weak = np.isin(SUBSKILLS, mine[0].job.profile.weak_subskills)
    nsc = [s for s in summaries if s.variant == "nsc" and s.profile == profile]
    expert_level = tuple(k for k in SUBSKILLS if k in levels and any(k in s.rmse_by for s in nsc)
                         and np.mean([s.rmse_by[k] for s in nsc if k in s.rmse_by]) <= levels[k])
    easy = np.isin(SUBSKILLS, expert_level)
    designed = np.concatenate([get_task(r.job.task).subskill for r in mine])
    assistance = np.concatenate([1.0 - r.alpha for r in mine])
    alpha_one = np.concatenate([r.alpha >= 1.0 for r in mine])
    in_weak = weak[designed]

    def mean(values: np.ndarray) -> float:
        return float(values.mean()) if values.size else float("nan")

    total = assistance.sum()  # no expert level known (no expert flights) or no assistance: needless undefined
    return Targeting(mean(assistance[in_weak]), mean(assistance[~in_weak]),
                     float(assistance[easy[designed]].sum() / total) if total > 0 and levels else float("nan"),
                     mean(alpha_one[in_weak]), expert_level)


def format_targeting(records: Sequence[RunRecord], summaries: Sequence[Summary], variants: Sequence[str],
                     levels: dict[str, float]) -> str:
    """Markdown: per variant (not NSC) and profile, then the mean over profiles, the targeting metrics."""
    profiles = list(dict.fromkeys(r.job.profile.name for r in records))
    lines = ["| variant | profile | weak | expert-level without correction | assistance in weak | in strong "
             "| needless | missed need |", "|---|---|---|---|---|---|---|---|"]

    def row(variant: str, name: str, weak: str, easy: str, t: Sequence[float]) -> str:
        cells = [_figure(t[0], "{:.2f}"), _figure(t[1], "{:.2f}"), _figure(100 * t[2], "{:.0f}%"),
                 _figure(100 * t[3], "{:.0f}%")]
        return f"| {variant} | {name} | {weak} | {easy} | " + " | ".join(cells) + " |"

    for variant in (v for v in variants if v != "nsc"):
        rows = []
        for profile in profiles:
            t = targeting(records, summaries, variant, profile, levels)
            weak = next(r.job.profile.weak_subskills for r in records if r.job.profile.name == profile)
            rows.append((t.weak, t.strong, t.needless, t.missed))
            lines.append(row(variant, profile, ", ".join(weak), ", ".join(t.expert_level), rows[-1]))
        lines.append(row(variant, "**mean**", "", "", [_mean(column) for column in zip(*rows)]))
    return "\n".join(lines)


def _mean(values: Iterable[float]) -> float:
    """Mean of the defined values (NaN if none): a pilot without weak ticks in these tasks does not count."""
    defined = [v for v in values if np.isfinite(v)]
    return float(np.mean(defined)) if defined else float("nan")


def _figure(value: float, form: str) -> str:
    return form.format(value) if np.isfinite(value) else "-"
