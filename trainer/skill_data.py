"""The skill models' data: labelled runs, the split by pilot, and the samplers training draws from.

``load_labelled(data, dataset)`` joins ``<dataset>.parquet`` with its HSMM labels
(``<dataset>.labels.parquet``, written by ``copilot train hsmm``) into :class:`LabelledRun`
objects. The HSMM label is the learning target; the designed sub-skill rides along for the
evaluation only.

Samplers (pure functions of arrays and a ``np.random.Generator``):

* :func:`chunk_starts` tiles each run with chunks of ``length`` ticks at a random phase; the
  classifier runs over a chunk from a zero state and is supervised past its burn-in.
* :class:`BalancedSampler` draws a discriminator batch with equal counts per (class, sub-skill)
  cell, so that 0.5 is the neutral score for every sub-skill.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from copilot.conventions import SUBSKILLS
from copilot.skills.features import tracking_error
from trainer.datasets import load_runs, read_metadata, subskill_index
from trainer.labels import load_labels

__all__ = ["DataError", "LabelledRun", "load_labelled", "default_holdout", "split_by_pilot", "stack",
           "chunk_starts", "BalancedSampler"]


class DataError(ValueError):
    """Missing or inconsistent datasets or labels."""


@dataclass(frozen=True)
class LabelledRun:
    """One demonstration with its HSMM labels, as the skill models see it."""

    pilot: str
    group: str
    level: int
    task: str
    weak: tuple[str, ...]  # the profile's weak sub-skills (uneven pilots), from the dataset metadata
    xu: np.ndarray  # (T, 16) raw [x, u], float32
    error: np.ndarray  # (T, 7) tracking error against the task reference
    label: np.ndarray  # (T,) HSMM sub-skill index: the target
    designed: np.ndarray  # (T,) designed sub-skill index: evaluation only


def load_labelled(data: str | Path, dataset: str, labels: str | Path | None = None) -> list[LabelledRun]:
    """The runs of ``<data>/<dataset>.parquet`` joined with ``<labels or data>/<dataset>.labels.parquet``."""
    path, labels_path = Path(data) / f"{dataset}.parquet", Path(labels or data) / f"{dataset}.labels.parquet"
    if not path.is_file():
        raise DataError(f"dataset not found: {path}: make it with `copilot data generate --out {data}`, then label "
                        f"it with `copilot train hsmm --data {data}` (or run the whole chain: `make reproduce`)")
    if not labels_path.is_file():
        raise DataError(f"labels not found: {labels_path} (run `copilot train hsmm --data {data} "
                        f"--datasets expert novice ...` with {dataset} among the datasets)")
    runs, table = load_runs(path), load_labels(labels_path)
    lengths = [len(r.time) for r in runs]
    if len(table["run"]) != sum(lengths) or not np.array_equal(
            table["run"], np.repeat([r.run for r in runs], lengths)):
        raise DataError(f"{labels_path} does not match {path} row for row (relabel after regenerating data)")
    weak = {p["name"]: tuple(p.get("weak", ())) for p in read_metadata(path)["profiles"]}
    targets = np.split(subskill_index(table["subskill"]), np.cumsum(lengths)[:-1])
    return [
        LabelledRun(r.pilot, r.group, r.level, r.task, weak.get(r.pilot, ()),
                    r.features.astype(np.float32), tracking_error(r.state, r.reference).astype(np.float32),
                    z, r.designed_subskill)
        for r, z in zip(runs, targets)
    ]


def default_holdout(expert: Sequence[LabelledRun], novice: Sequence[LabelledRun]) -> tuple[str, ...]:
    """The last expert and the last novice profile (in file order): held out of all training."""
    return (expert[-1].pilot, novice[-1].pilot)


def split_by_pilot(runs: Sequence[LabelledRun], holdout: Sequence[str]) -> tuple[list, list]:
    """(training runs, held-out runs): whole pilots, never windows."""
    return [r for r in runs if r.pilot not in holdout], [r for r in runs if r.pilot in holdout]


def stack(runs: Sequence[LabelledRun], stride: int = 1, offset: int = 0) -> dict[str, np.ndarray]:
    """Every ``stride``-th tick of the runs as flat arrays ``xu, error, label, designed, expert``."""
    take = [slice(offset % stride, None, stride)] * len(runs)
    return {
        "xu": np.concatenate([r.xu[s] for r, s in zip(runs, take)]),
        "error": np.concatenate([r.error[s] for r, s in zip(runs, take)]),
        "label": np.concatenate([r.label[s] for r, s in zip(runs, take)]),
        "designed": np.concatenate([r.designed[s] for r, s in zip(runs, take)]),
        "expert": np.concatenate([np.full(len(r.label[s]), r.group == "expert") for r, s in zip(runs, take)]),
    }


def chunk_starts(lengths: Sequence[int], length: int, rng: np.random.Generator) -> np.ndarray:
    """(K, 2) ``(run, start)`` of non-overlapping chunks tiling every run from a random phase."""
    rows = []
    for i, n in enumerate(lengths):
        if n < length:
            continue
        starts = np.arange(rng.integers(0, length), n - length + 1, length)
        rows.append(np.column_stack([np.full(len(starts), i), starts]))
    return np.concatenate(rows) if rows else np.empty((0, 2), dtype=np.int64)


class BalancedSampler:
    """Draws batches with equal counts per (expert/novice, sub-skill) cell present; cells indexed once."""

    def __init__(self, expert: np.ndarray, label: np.ndarray):
        cells = [np.flatnonzero((expert == e) & (label == z)) for e in (True, False) for z in range(len(SUBSKILLS))]
        self.cells = [c for c in cells if len(c)]

    def __call__(self, batch: int, rng: np.random.Generator) -> np.ndarray:
        """``batch`` indices, drawn with replacement, about ``batch / cells`` from each cell, shuffled."""
        per = -(-batch // len(self.cells))
        drawn = np.concatenate([c[rng.integers(0, len(c), per)] for c in self.cells])
        return drawn[rng.permutation(len(drawn))[:batch]]
