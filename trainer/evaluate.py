"""`copilot eval`: the paper's two scenarios through the shipped decision core, written up as a report.

Reads top to bottom: config, plan the jobs, fly them (:mod:`trainer.eval_campaign`), reduce
them (:mod:`trainer.eval_report`), draw (:mod:`trainer.eval_figures`), write ``report.md``,
the PNGs and the Parquet results into ``out``.

* progressive (paper Fig. 3): ``progressive-1..10`` x ``runs`` (10) x tasks A, B, C under
  MD-SC, with NSC as the shadow flight of the same seeds;
* uneven (paper Table 2, Fig. 4): ``uneven-1..3`` x ``runs`` (6) x tasks A, B, C under every
  variant: NSC, SD-SC, MD-SC, MD-SC with our smoothed authority, with the paper's argmax
  confidence rule, with the reference-aware discriminator, and the two ablations (the
  unconditioned D with per-sub-skill memory, the conditional D with one global score);
* confusable: ``confusable-1..5`` x ``runs`` (4) x tasks A, B, C under every variant, pilots
  whose fault is another sub-skill's motion flown well, where only conditioning on the
  sub-skill can tell the fault from good flying.

Each scenario but progressive gets paired differences with bootstrap CIs and the targeting
metrics (:mod:`trainer.eval_stats`); the expert set flies under NSC alone (``runs["expert"]``,
2) to say what error is expert-level. The models were trained on the expert and novice sets
only; the evaluation profiles are never tuned on.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from copilot.conventions import SUBSKILLS
from sim.pilots import PilotProfile
from sim.profile_files import profile_sets
from sim.tasks import TASK_NAMES
from trainer.eval_campaign import BATCH, VARIANTS, RunRecord, plan, run_jobs
from trainer.eval_figures import (
    plot_assistance_by_profile,
    plot_error_vs_assistance,
    plot_online_run,
    plot_progression,
)
from trainer.eval_report import (
    Summary,
    format_reductions,
    format_table2,
    progression,
    read_records,
    summarise,
    table2,
    write_parquet,
)
from trainer.eval_stats import (
    BOOTSTRAP_SEED,
    RESAMPLES,
    compare,
    expert_levels,
    format_paired,
    format_targeting,
    stated_differences,
)

__all__ = ["EvalConfig", "SCENARIOS", "evaluate", "report_again"]

SCENARIOS = ("progressive", "uneven", "confusable")
PROGRESSIVE_VARIANTS = ("nsc", "md-sc")
EXPERT_REFERENCE = "expert"
"""The scenario name of the expert set's NSC flights: what error is expert-level, per sub-skill."""


@dataclass(frozen=True)
class EvalConfig:
    """What ``copilot eval`` runs."""

    scenarios: tuple[str, ...] = SCENARIOS
    """progressive (Fig. 3), uneven (Table 2, Fig. 4), or both"""
    out: Path = Path("runs/eval")
    """folder for report.md, the figures and the Parquet results"""
    bundle: Path | None = None
    """model bundle (default: the one shipped in the package)"""
    variants: tuple[str, ...] = tuple(VARIANTS)
    """decision-core variants the uneven scenario compares (NSC always flies too)"""
    runs: dict[str, int] = field(default_factory=lambda: {"progressive": 10, "uneven": 6, "confusable": 4,
                                                          "expert": 2})
    """runs per profile per task (paper III.C); ``expert``: the NSC flights that set the expert level"""
    tasks: tuple[str, ...] = TASK_NAMES
    """tasks flown"""
    profiles: tuple[PilotProfile, ...] = ()
    """a user's own profiles: each group is evaluated like the uneven scenario"""
    seed: int = 0
    """seed of the pilots' noise"""
    workers: int | None = None
    """processes (default: every core)"""
    ray: str | None = None
    """run on Ray: ``auto``, ``ray://HOST:PORT`` or ``local`` (default: a local process pool)"""
    batch: int = BATCH
    """jobs of one task flown side by side in one lockstep batch; 0: each decision core alone (the per-run path)"""
    progress: bool = True
    """show a progress bar"""
    levels: tuple[int, ...] | None = None
    """progressive levels flown (default: all ten)"""
    fig4: tuple[str, str, int] = ("C", "uneven-2", 1)
    """task, profile and run (0-based) of the Fig. 4 demonstration (paper: C, pilot 2, run 2)"""


def _variants(config: EvalConfig) -> tuple[str, ...]:
    """The uneven scenario's variants: NSC first (the baseline every reduction is against), then the rest."""
    return ("nsc",) + tuple(v for v in config.variants if v != "nsc")


def _jobs(config: EvalConfig):
    sets = profile_sets(config.profiles)
    variants = _variants(config)
    jobs = []
    for scenario in config.scenarios:
        chosen = PROGRESSIVE_VARIANTS if scenario == "progressive" else variants
        profiles = [p for p in sets[scenario] if scenario != "progressive" or config.levels is None
                    or p.level in config.levels]
        jobs += plan(scenario, profiles, config.tasks, config.runs.get(scenario, 6), chosen, config.seed)
    groups = list(dict.fromkeys(p.group for p in config.profiles))
    for group in groups:
        jobs += plan(group, sets[group], config.tasks, config.runs.get("uneven", 6), variants, config.seed)
    if groups or set(config.scenarios) - {"progressive"}:  # the expert level the targeting metrics need
        jobs += plan(EXPERT_REFERENCE, sets["expert"], config.tasks, config.runs.get("expert", 2), ("nsc",),
                     config.seed)
    return jobs


def _uneven_section(name: str, records: Sequence[RunRecord], variants, out: Path, config: EvalConfig,
                    levels: dict[str, float]) -> list[str]:
    summaries = [summarise(r) for r in records]
    mine = [r for r in records if r.job.scenario == name]
    lines = [f"## {name}: error and assistance per sub-skill (paper Table 2)", ""]
    for title, tasks in (("task C alone", ("C",)), ("all tasks pooled", None)):
        if tasks and not set(tasks) & set(config.tasks):
            continue
        chosen = [s for s in summaries if tasks is None or s.task in tasks]
        md_vs_sd = ({k: error for k, (error, _) in compare(chosen, "md-sc", "sd-sc").items()}
                    if {"md-sc", "sd-sc"} <= set(variants) else None)
        lines += [f"### {title}", "", format_table2(table2(mine, variants, tasks), paper=name == "uneven",
                                                    md_vs_sd=md_vs_sd), ""]
    lines += _paired_section(summaries, variants)
    lines += ["### Targeting (all tasks pooled)", "",
              "Weak sub-skills come from the profiles, not the models. Assistance is the mean 1 - alpha over "
              "the ticks of the weak and of the strong sub-skills; needless: the share of all assistance given "
              "in sub-skills the pilot already flies at expert level without correction (its NSC error no "
              "worse than the worst expert pilot's: "
              + (", ".join(f"{k} {v:.2f} m" for k, v in levels.items()) or "no expert flights in these results")
              + "); missed need: the share of "
              "weak-sub-skill ticks flown at alpha 1.", "",
              format_targeting(mine, summaries, variants, levels), ""]
    lines += ["### Where the gain comes from (all tasks pooled)", "",
              "Error reduction against NSC @ mean assistance, per sub-skill. md-sc: the conditional D with a score "
              "per sub-skill; uncond-subskill: the unconditioned D with a score per sub-skill (z picks the memory); "
              "cond-global: the conditional D with one global score; sd-sc: the unconditioned D with one global "
              "score; md-sc-ref: the reference-aware conditional D; md-sc-plan: md-sc with z from the task's plan "
              "(md-sc-plan-1s: the classifier's z once it has disagreed with the plan for 1 s).", "",
              format_reductions(table2(mine, variants)), ""]
    weak = {p: next(r.job.profile.weak_subskills for r in mine if r.job.profile.name == p)
            for p in dict.fromkeys(r.job.profile.name for r in mine)}
    figure = plot_assistance_by_profile(out / f"{name}_assistance.png", summaries, weak)
    lines += ["### Where the assistance went", "", f"![assistance by profile]({figure.name})", "",
              "| profile | weak | " + " | ".join(SUBSKILLS) + " |", "|---|---|" + "---|" * len(SUBSKILLS)]
    for profile, weak_ones in weak.items():
        cells = []
        for k in SUBSKILLS:
            values = [s.assistance_by[k] for s in summaries if s.profile == profile and s.variant == "md-sc"
                      and k in s.assistance_by]
            cells.append(f"{np.mean(values):.2f}{' *' if k in weak_ones else ''}" if values else "-")
        lines.append(f"| {profile} | {', '.join(weak_ones)} | " + " | ".join(cells) + " |")
    lines += ["", "(md-sc mean assistance; * marks a weak sub-skill)", ""]
    figure = plot_error_vs_assistance(out / f"{name}_error_vs_assistance.png",
                                      [s for s in summaries if s.scenario == name], [v for v in variants if v != "nsc"])
    lines += ["### Error reduction against assistance", "", f"![error vs assistance]({figure.name})", ""]
    lines += ["### Authority: switches per minute", "", "| variant | error, m | assistance | alpha switches / min |",
              "|---|---|---|---|"]
    for variant in variants:
        runs = [s for s in summaries if s.scenario == name and s.variant == variant]
        lines.append(f"| {variant} | {np.mean([s.rmse for s in runs]):.2f} | {np.mean([s.assistance for s in runs]):.2f} "
                     f"| {np.mean([s.switches_per_min for s in runs]):.1f} |")
    lines.append("")
    task, profile, run = config.fig4
    shown = {r.variant: r for r in mine if (r.job.task, r.job.profile.name, r.job.run) == (task, profile, run)
             and r.variant in ("md-sc", "sd-sc")}
    if shown:
        figure = plot_online_run(out / f"{name}_fig4.png", shown)
        lines += [f"### An online run (paper Fig. 4): task {task}, {profile}, run {run + 1}", "",
                  f"![online run]({figure.name})", ""]
    return lines


def _paired_section(summaries: Sequence[Summary], variants: Sequence[str]) -> list[str]:
    """Every variant against md-sc and sd-sc on the same runs; the text names only differences whose CI excludes 0."""
    lines = ["### Paired differences (all tasks pooled)", "",
             "Each variant minus md-sc and minus sd-sc on the same runs (same pilot, task, run and hand): the "
             "mean per-run difference in error and in assistance with its 95% bootstrap CI over runs "
             f"({RESAMPLES:,} resamples, seed {BOOTSTRAP_SEED}) and the Wilcoxon signed-rank p-value. Bold: the CI "
             "excludes 0.", ""]
    for a, b in (("md-sc", "sd-sc"), ("md-sc-smooth", "md-sc"), ("md-sc-ref", "md-sc"), ("md-sc-plan", "md-sc"),
                 ("md-sc-plan-1s", "md-sc-plan")):
        if {a, b} <= set(variants):
            lines += ["- " + stated_differences(compare(summaries, a, b), a, b)]
    return lines + ["", format_paired(summaries, variants), ""]


def _progressive_section(records: Sequence[RunRecord], out: Path, config: EvalConfig) -> list[str]:
    summaries = [summarise(r) for r in records if r.job.scenario == "progressive"]
    panels = [progression(summaries, task) for task in config.tasks]
    figure = plot_progression(out / "progressive_fig3.png", panels)
    lines = ["## progressive: assistance against proficiency (paper Fig. 3)", "", f"![Fig. 3]({figure.name})", "",
             "| task | level | RMSE without correction, m | md-sc assistance |", "|---|---|---|---|"]
    for p in panels:
        for i, level in enumerate(p.levels):
            lines.append(f"| {p.task} | {level} | {p.rmse[i]:.2f} +- {p.rmse_std[i]:.2f} "
                         f"| {p.assistance[i]:.2f} +- {p.assistance_std[i]:.2f} |")
    lines += ["", "Spearman correlation of assistance with level (target <= -0.9 on every task): "
              + ", ".join(f"{p.task} {p.spearman:+.2f}" for p in panels), ""]
    return lines


def evaluate(config: EvalConfig) -> Path:
    """Run the campaign and write ``out/report.md``; returns its path."""
    unknown = sorted(set(config.scenarios) - set(SCENARIOS))
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; choose from {', '.join(SCENARIOS)}")
    from copilot.skills.bundle import load_bundle

    bundle = load_bundle(config.bundle)  # a bad bundle fails here, before any flying
    started = time.perf_counter()
    records = run_jobs(_jobs(config), config.bundle, config.workers, config.progress, config.ray, config.batch)
    elapsed = time.perf_counter() - started
    config.out.mkdir(parents=True, exist_ok=True)
    write_parquet(config.out, records, [summarise(r) for r in records])
    return write_report(config, bundle, records, f"flown in {elapsed:.0f} s")


def report_again(config: EvalConfig) -> Path:
    """Rewrite ``out/report.md`` from the results a campaign left there, without flying."""
    from copilot.skills.bundle import load_bundle

    path = config.out / "ticks.parquet"
    if not path.is_file():
        raise ValueError(f"no results to report on: {path} is missing (run copilot eval first)")
    return write_report(config, load_bundle(config.bundle), read_records(config.out), "read back from ticks.parquet")


def write_report(config: EvalConfig, bundle, records: Sequence[RunRecord], provenance: str) -> Path:
    """``out/report.md`` and its figures from flown runs on ``bundle``."""
    variants = _variants(config)
    out = config.out
    lines = ["# Evaluation", "",
             f"Bundle `{config.bundle or 'shipped default'}` (package {bundle.manifest.get('package_version', '?')}, "
             f"training seed {bundle.manifest.get('training', {}).get('seed', '?')}); pilots' seed {config.seed}; "
             f"{len(records)} runs of {sum(len(r.error) for r in records):,} ticks {provenance}.",
             "Per-run and per-tick results: `runs.parquet`, `ticks.parquet`.", ""]
    scenarios = {r.job.scenario for r in records}
    if "progressive" in scenarios:
        lines += _progressive_section(records, out, config)
    levels = expert_levels(summarise(r) for r in records if r.job.scenario == EXPERT_REFERENCE)
    for name in [s for s in config.scenarios if s != "progressive"] + list(dict.fromkeys(p.group for p in config.profiles)):
        if name in scenarios:
            lines += _uneven_section(name, [r for r in records if r.job.scenario == name], variants, out, config,
                                     levels)
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report
