"""The skill models' figures: online classifier accuracy, discriminator AUC and scores, rank checks.

Everything is scored through a :class:`copilot.skills.bundle.Bundle`, so what is measured is the
code that ships. Discriminators are conditioned on each tick's HSMM label (the sub-skill they
were trained under); the designed segments serve only as ground truth (accuracy against them,
and the uneven pilots' weak sub-skills, which are designed).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view
from scipy.stats import rankdata, spearmanr

from copilot.conventions import STATE_DIM, SUBSKILLS
from copilot.skills.bundle import DISCRIMINATORS, Bundle, softmax, window_probabilities
from trainer.skill_data import LabelledRun, stack

__all__ = ["auc", "confusion", "online_predictions", "window_predictions", "accuracies", "classifier_report",
           "discriminator_report"]


def auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """ROC AUC of scores (Mann-Whitney with tied ranks): P(positive scores above negative)."""
    if len(positive) == 0 or len(negative) == 0:
        return float("nan")
    ranks = rankdata(np.concatenate([positive, negative]))
    return float((ranks[:len(positive)].sum() - len(positive) * (len(positive) + 1) / 2)
                 / (len(positive) * len(negative)))


def confusion(true: np.ndarray, predicted: np.ndarray, classes: int = len(SUBSKILLS)) -> np.ndarray:
    """(classes, classes) counts: rows true, columns predicted."""
    return np.bincount(true * classes + predicted, minlength=classes * classes).reshape(classes, classes)


def online_predictions(bundle: Bundle, xu: np.ndarray) -> np.ndarray:
    """(T,) sub-skill the online (streaming) classifier names at each tick of one run, as the co-pilot runs it."""
    stream = bundle.streaming()
    return np.array([np.argmax(stream.push(row[:STATE_DIM], row[STATE_DIM:])) for row in xu], dtype=np.int64)


def window_predictions(bundle: Bundle, xu: np.ndarray, every: int, batch: int = 512) -> np.ndarray:
    """(T,) sub-skill the window classifier (the reference) names at each tick of one run.

    Called at ticks 0, every, 2 every, ... on the last ``bundle.window`` ticks (fewer at the
    start), its answer held until the next call. The early windows are prefixes of the first
    ``window`` ticks, so one pass over them from a zero state gives all their answers.
    """
    window, ticks = bundle.window, len(xu)
    calls = np.arange(0, ticks, every)
    early, full = calls[calls < window - 1], calls[calls >= window - 1]
    named = np.empty(len(calls), dtype=np.int64)
    with torch.inference_mode():
        logits = bundle.classifier(torch.from_numpy(bundle.features(xu[None, :window])))[0].numpy()
    named[:len(early)] = softmax(logits[early]).argmax(-1)
    windows = sliding_window_view(xu, (min(window, ticks), xu.shape[1]))[:, 0]  # (T - window + 1, window, 16)
    for first in range(0, len(full), batch):
        ends = full[first:first + batch]
        named[len(early) + first:len(early) + first + len(ends)] = window_probabilities(
            bundle.classifier, bundle.features, windows[ends - window + 1]).argmax(-1)
    return named[np.arange(ticks) // every]


def accuracies(runs: Sequence[LabelledRun], named: Sequence[np.ndarray]) -> dict:
    """Per group and over all: the fraction of ticks whose named sub-skill is the HSMM label, and the designed one."""
    report = {}
    for group in sorted({r.group for r in runs}) + ["all"]:
        mine = [i for i, r in enumerate(runs) if group in ("all", r.group)]
        predicted = np.concatenate([named[i] for i in mine])
        report[group] = {"accuracy_hsmm": float((predicted == np.concatenate([runs[i].label for i in mine])).mean()),
                         "accuracy_designed": float(
                             (predicted == np.concatenate([runs[i].designed for i in mine])).mean())}
    return report


def classifier_report(bundle: Bundle, runs: Sequence[LabelledRun], every: int) -> dict:
    """Online (streaming) accuracy per group with recall and confusions; the window classifier's beside it.

    ``every``: the window classifier's call period, as it ran online before the streaming one.
    """
    named = [online_predictions(bundle, r.xu) for r in runs]
    report = {"window": {"classify_every": every, **accuracies(
        runs, [window_predictions(bundle, r.xu, every) for r in runs])}}
    for group, figures in accuracies(runs, named).items():
        mine = [i for i, r in enumerate(runs) if group in ("all", r.group)]
        predicted = np.concatenate([named[i] for i in mine])
        label = np.concatenate([runs[i].label for i in mine])
        designed = np.concatenate([runs[i].designed for i in mine])
        counts = confusion(label, predicted)
        report[group] = {
            **figures,
            "recall_hsmm": {s: float(counts[i, i] / max(counts[i].sum(), 1)) for i, s in enumerate(SUBSKILLS)},
            "confusion_hsmm": counts.tolist(),
            "confusion_designed": confusion(designed, predicted).tolist(),
        }
    return report


def _mean(values: np.ndarray) -> float:
    return float(values.mean()) if len(values) else float("nan")


def _scores(bundle: Bundle, kind: str, ticks: dict[str, np.ndarray], shift: int = 0) -> np.ndarray:
    """Scores of ``kind`` on stacked ticks under their HSMM label, or the label ``shift`` places on."""
    label = (ticks["label"] + shift) % len(SUBSKILLS)
    return bundle.score_ticks(kind, ticks["xu"], label, ticks["error"])


def holdout_scores(bundle: Bundle, kind: str, ticks: dict[str, np.ndarray]) -> dict:
    """Per HSMM sub-skill: AUC expert vs novice, mean expert and novice score, expert under wrong labels."""
    score, expert = _scores(bundle, kind, ticks), ticks["expert"]
    wrong = (np.mean([_scores(bundle, kind, ticks, shift) for shift in range(1, len(SUBSKILLS))], axis=0)
             if DISCRIMINATORS[kind].conditions else None)
    report = {}
    for z, name in enumerate(SUBSKILLS):
        here = ticks["label"] == z
        report[name] = {
            "auc": auc(score[here & expert], score[here & ~expert]),
            "expert_mean": _mean(score[here & expert]),
            "novice_mean": _mean(score[here & ~expert]),
            **({"expert_wrong_subskill_mean": _mean(wrong[here & expert])} if wrong is not None else {}),
        }
    return report


def progressive_scores(bundle: Bundle, kind: str, runs: Sequence[LabelledRun], stride: int) -> dict:
    """Per task: mean score per proficiency level and Spearman's rho of score against level."""
    report = {}
    for task in sorted({r.task for r in runs}):
        levels = sorted({r.level for r in runs if r.task == task})
        means = [_mean(_scores(bundle, kind, stack([r for r in runs if r.task == task and r.level == level], stride)))
                 for level in levels]
        rho = spearmanr(levels, means).statistic if len(levels) > 1 else float("nan")
        report[task] = {"levels": levels, "mean_score": means, "spearman": float(rho)}
    return report


def uneven_scores(bundle: Bundle, kind: str, runs: Sequence[LabelledRun], stride: int) -> dict:
    """Per uneven profile: mean score per designed sub-skill and whether its weak ones score lowest."""
    report = {}
    for pilot in sorted({r.pilot for r in runs}):
        mine = [r for r in runs if r.pilot == pilot]
        ticks = stack(mine, stride)
        score = _scores(bundle, kind, ticks)
        means = {s: _mean(score[ticks["designed"] == z]) for z, s in enumerate(SUBSKILLS)}
        weak = [s for s in mine[0].weak if not np.isnan(means[s])]
        strong = [s for s in SUBSKILLS if s not in weak and not np.isnan(means[s])]
        lowest = bool(weak and strong and max(means[s] for s in weak) < min(means[s] for s in strong))
        report[pilot] = {"weak": list(mine[0].weak), "mean_score": means, "weak_lowest": lowest}
    return report


def discriminator_report(bundle: Bundle, kind: str, holdout: dict[str, np.ndarray],
                         progressive: Sequence[LabelledRun], uneven: Sequence[LabelledRun], stride: int) -> dict:
    """Every figure of discriminator ``kind``: held-out pilots, then progressive and uneven (if given)."""
    report = {"holdout": holdout_scores(bundle, kind, holdout)}
    if progressive:
        report["progressive"] = progressive_scores(bundle, kind, progressive, stride)
    if uneven:
        report["uneven"] = uneven_scores(bundle, kind, uneven, stride)
    return report
