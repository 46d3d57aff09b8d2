"""The evaluation's numbers and figures from flown runs: Table 2, Fig. 3, Fig. 4 and the ablations.

Conventions (paper IV): a run's error in a sub-skill is the RMSE of its position error over the
ticks of that sub-skill's designed segments; Table 2 reports its mean +- std over runs (the
per-tick std too), the reduction of the mean against NSC on the same pilots and seeds, and
the assistance ``1 - alpha`` as mean +- std over those ticks. Fig. 3's blue line is the NSC
flight of the same pilots and seeds (the "raw user state without autonomous correction"),
its orange line MD-SC's mean assistance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy.stats import spearmanr

from copilot.conventions import AUTHORITY_LEVELS, DT, SUBSKILLS
from sim.tasks import get_task
from trainer.eval_campaign import RunRecord

__all__ = [
    "PAPER_TABLE2",
    "Summary",
    "by_subskill",
    "summarise",
    "table2",
    "format_table2",
    "format_reductions",
    "progression",
    "write_parquet",
    "read_records",
]

PAPER_TABLE2 = {  # sub-skill -> framework -> (error mean, std, assistance mean, std); paper Table 2
    "hover": {"nsc": (1.72, 2.13, 0.0, 0.0), "sd-sc": (1.53, 2.37, 0.40, 0.38), "md-sc": (0.98, 1.46, 0.40, 0.43)},
    "turn": {"nsc": (1.84, 1.37, 0.0, 0.0), "sd-sc": (1.01, 0.61, 0.56, 0.31), "md-sc": (0.71, 0.63, 0.76, 0.28)},
    "strafe": {"nsc": (1.70, 1.67, 0.0, 0.0), "sd-sc": (0.51, 0.64, 0.39, 0.23), "md-sc": (0.43, 0.55, 0.56, 0.28)},
    "ascend_descend": {"nsc": (3.11, 3.38, 0.0, 0.0), "sd-sc": (3.12, 3.92, 0.48, 0.27),
                       "md-sc": (1.92, 2.33, 0.67, 0.29)},
    "slow_stop": {"nsc": (2.59, 2.64, 0.0, 0.0), "sd-sc": (1.47, 1.69, 0.31, 0.27), "md-sc": (1.12, 1.33, 0.49, 0.36)},
}


@dataclass(frozen=True)
class Summary:
    """One flown run reduced to per-sub-skill figures."""

    scenario: str
    profile: str
    level: int
    task: str
    run: int
    variant: str
    rmse: float
    assistance: float
    switches_per_min: float
    rmse_by: dict[str, float]  # per designed sub-skill present in the task
    assistance_by: dict[str, float]


def by_subskill(designed: np.ndarray, error: np.ndarray, alpha: np.ndarray) -> dict[str, tuple[float, float]]:
    """Per designed sub-skill present: (RMSE of ``error``, mean ``alpha``) over its ticks."""
    return {s: (float(np.sqrt(np.mean(error[designed == i] ** 2))), float(alpha[designed == i].mean()))
            for i, s in enumerate(SUBSKILLS) if (designed == i).any()}


def summarise(record: RunRecord) -> Summary:
    per = by_subskill(get_task(record.job.task).subskill, record.error, record.alpha)
    # A switch is a change of authority level (the nearest of the set), so a slewing alpha counts once.
    levels = np.argmin(np.abs(record.alpha[:, None] - np.asarray(AUTHORITY_LEVELS)), axis=1)
    switches = np.count_nonzero(np.diff(levels)) / (len(record.alpha) * DT / 60.0)
    job = record.job
    return Summary(job.scenario, job.profile.name, job.profile.level, job.task, job.run, record.variant,
                   float(np.sqrt(np.mean(record.error**2))), float(1.0 - record.alpha.mean()), float(switches),
                   {k: rmse for k, (rmse, _) in per.items()}, {k: 1.0 - alpha for k, (_, alpha) in per.items()})


@dataclass(frozen=True)
class Cell:
    """One Table 2 entry: a variant in a sub-skill."""

    rmse: float  # mean over runs of the per-run RMSE
    rmse_std: float  # std over runs
    tick_std: float  # std of the per-tick position error
    reduction: float | None  # % of NSC's mean RMSE removed (None for NSC itself)
    assistance: float  # mean of 1 - alpha over the sub-skill's ticks
    assistance_std: float
    runs: int


def table2(records: Sequence[RunRecord], variants: Sequence[str], tasks: Sequence[str] | None = None,
           ) -> dict[str, dict[str, Cell]]:
    """sub-skill -> variant -> Cell, over the records of ``tasks`` (all if None)."""
    chosen = [r for r in records if tasks is None or r.job.task in tasks]
    table: dict[str, dict[str, Cell]] = {}
    for i, s in enumerate(SUBSKILLS):
        row = {}
        for variant in variants:
            per_run, errors, assistance = [], [], []
            for r in chosen:
                if r.variant != variant:
                    continue
                mask = get_task(r.job.task).subskill == i
                if mask.any():
                    per_run.append(np.sqrt(np.mean(r.error[mask] ** 2)))
                    errors.append(r.error[mask])
                    assistance.append(1.0 - r.alpha[mask])
            if per_run:
                errors, assistance = np.concatenate(errors), np.concatenate(assistance)
                row[variant] = Cell(float(np.mean(per_run)), float(np.std(per_run)), float(errors.std()), None,
                                    float(assistance.mean()), float(assistance.std()), len(per_run))
        if "nsc" in row:
            base = row["nsc"].rmse
            row = {v: c if v == "nsc" else replace(c, reduction=100.0 * (1.0 - c.rmse / base)) for v, c in row.items()}
        if row:
            table[s] = row
    return table


def format_table2(table: dict[str, dict[str, Cell]], paper: bool = True, md_vs_sd: dict[str, object] | None = None,
                  ) -> str:
    """Markdown: per sub-skill and variant, error, reduction and assistance, the paper's beside.

    ``md_vs_sd`` (sub-skill -> the paired MD-SC - SD-SC error difference with its CI) fills a column
    on the md-sc rows.
    """
    diff = md_vs_sd is not None
    lines = ["| sub-skill | framework | error, m (mean +- std over runs) | per-tick std | vs NSC | assistance "
             + ("| MD-SC - SD-SC error, m [95% CI] " if diff else "")
             + ("| paper error | paper vs NSC | paper assistance |" if paper else "|"),
             "|---|---|---|---|---|---|" + ("---|" if diff else "") + ("---|---|---|" if paper else "")]
    for s, row in table.items():
        for variant, c in row.items():
            reduction = "" if c.reduction is None else f"{c.reduction:+.1f}%"
            line = (f"| {s} | {variant} | {c.rmse:.2f} +- {c.rmse_std:.2f} | {c.tick_std:.2f} | {reduction} "
                    f"| {c.assistance:.2f} +- {c.assistance_std:.2f} |")
            if diff:
                line += f" {md_vs_sd.get(s, '') if variant == 'md-sc' else ''} |"
            if paper:
                ref = PAPER_TABLE2.get(s, {}).get(variant)
                if ref is None:
                    line += " | | |"
                else:
                    nsc = PAPER_TABLE2[s]["nsc"][0]
                    paper_reduction = "" if variant == "nsc" else f"{100 * (1 - ref[0] / nsc):+.1f}%"
                    line += f" {ref[0]:.2f} +- {ref[1]:.2f} | {paper_reduction} | {ref[2]:.2f} +- {ref[3]:.2f} |"
            lines.append(line)
    return "\n".join(lines)


def format_reductions(table: dict[str, dict[str, Cell]]) -> str:
    """Markdown: per variant (rows), the error reduction against NSC and the assistance in each sub-skill."""
    subskills = list(table)
    variants = [v for v in dict.fromkeys(v for row in table.values() for v in row) if v != "nsc"]
    lines = ["| variant | " + " | ".join(subskills) + " |", "|---|" + "---|" * len(subskills)]
    for variant in variants:
        cells = [f"{row[variant].reduction:+.1f}% @ {row[variant].assistance:.2f}" if variant in row else "-"
                 for row in table.values()]
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@dataclass(frozen=True)
class Progression:
    """Fig. 3 for one task: per level, NSC RMSE and MD-SC assistance, mean and std over runs."""

    task: str
    levels: np.ndarray
    rmse: np.ndarray
    rmse_std: np.ndarray
    assistance: np.ndarray
    assistance_std: np.ndarray
    spearman: float  # of assistance against level


def progression(summaries: Sequence[Summary], task: str, variant: str = "md-sc") -> Progression:
    mine = [s for s in summaries if s.task == task and s.scenario == "progressive"]
    levels = np.array(sorted({s.level for s in mine}))

    def stats(values_of, name):
        values = [[values_of(s) for s in mine if s.level == level and s.variant == name] for level in levels]
        return np.array([np.mean(v) for v in values]), np.array([np.std(v) for v in values])

    rmse, rmse_std = stats(lambda s: s.rmse, "nsc")
    assistance, assistance_std = stats(lambda s: s.assistance, variant)
    rho = spearmanr(levels, assistance).statistic if len(levels) > 2 and np.ptp(assistance) > 0 else float("nan")
    return Progression(task, levels, rmse, rmse_std, assistance, assistance_std, float(rho))


def read_records(folder: Path) -> list[RunRecord]:
    """The runs ``write_parquet`` stored in ``folder/ticks.parquet``, to report on again without flying."""
    from sim.profile_files import get_profile
    from trainer.eval_campaign import Job

    table = pq.read_table(folder / "ticks.parquet")
    columns = {name: table.column(name).to_numpy() if not pa.types.is_dictionary(table.column(name).type)
               else np.asarray(table.column(name).to_pylist(), dtype=object) for name in table.column_names}
    ids = np.stack([columns[c].astype(str) for c in ("scenario", "profile", "task", "run", "variant")], axis=1)
    starts = np.flatnonzero(np.any(ids[1:] != ids[:-1], axis=1)) + 1
    records = []
    for a, b in zip(np.r_[0, starts], np.r_[starts, len(ids)]):
        scenario, profile, task, run, variant = ids[a]
        job = Job(scenario, get_profile(profile), task, int(run), (variant,))
        records.append(RunRecord(job, variant, columns["error"][a:b].astype(float), columns["alpha"][a:b].astype(float),
                                 columns["score"][a:b].astype(float), columns["predicted_subskill"][a:b], {}))
    return records


def write_parquet(folder: Path, records: Sequence[RunRecord], summaries: Sequence[Summary]) -> tuple[Path, Path]:
    """``runs.parquet`` (one row per run and variant) and ``ticks.parquet`` (one row per tick)."""
    folder.mkdir(parents=True, exist_ok=True)
    runs = pa.table({
        "scenario": [s.scenario for s in summaries], "profile": [s.profile for s in summaries],
        "level": pa.array([s.level for s in summaries], pa.int32()), "task": [s.task for s in summaries],
        "run": pa.array([s.run for s in summaries], pa.int32()), "variant": [s.variant for s in summaries],
        "rmse": [s.rmse for s in summaries], "assistance": [s.assistance for s in summaries],
        "switches_per_min": [s.switches_per_min for s in summaries],
        **{f"rmse_{k}": [s.rmse_by.get(k, float("nan")) for s in summaries] for k in SUBSKILLS},
        **{f"assistance_{k}": [s.assistance_by.get(k, float("nan")) for s in summaries] for k in SUBSKILLS},
    })
    runs_path = folder / "runs.parquet"
    pq.write_table(runs, runs_path)

    def per_tick(values_of, dtype):
        return pa.array(np.concatenate([values_of(r) for r in records]).astype(dtype))

    lengths = [len(r.error) for r in records]

    def per_run(values):  # one string per run -> a dictionary-encoded column over its ticks
        return pa.array(np.repeat(np.array(values, dtype=object), lengths).tolist()).dictionary_encode()

    ticks = pa.table({
        "scenario": per_run([r.job.scenario for r in records]),
        "profile": per_run([r.job.profile.name for r in records]),
        "task": per_run([r.job.task for r in records]),
        "run": pa.array(np.repeat([r.job.run for r in records], lengths).astype(np.int32)),
        "variant": per_run([r.variant for r in records]),
        "step": per_tick(lambda r: np.arange(len(r.error)), np.int32),
        "designed_subskill": per_tick(lambda r: get_task(r.job.task).subskill, np.int8),
        "predicted_subskill": per_tick(lambda r: r.subskill, np.int8),
        "error": per_tick(lambda r: r.error, np.float32),
        "alpha": per_tick(lambda r: r.alpha, np.float32),
        "score": per_tick(lambda r: r.score, np.float32),
    })
    ticks_path = folder / "ticks.parquet"
    pq.write_table(ticks, ticks_path, compression="zstd")
    return runs_path, ticks_path
