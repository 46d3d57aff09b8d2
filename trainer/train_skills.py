"""`copilot train classifier | discriminator | all`: from labelled datasets to a model bundle.

Read top to bottom, :func:`train` is the whole pipeline: config, seed, data (split by pilot),
normalisation, the classifier, the three discriminators, the expert distributions, the
figures on held-out pilots and the evaluation sets, then the bundle. ``parts`` picks the
stages; only ``all`` writes a bundle (a bundle holds every model).

Held out of all training: ``holdout`` pilots (default: the last expert and the last novice
profile of the datasets). The progressive and uneven datasets, when their files and labels
are present, are scored but never trained or tuned on.

The run folder (``out``) gets ``<model>.csv/.json`` (per-epoch ``losses/...`` and
``metrics/...``), ``<model>_losses.png``, ``confusion.png``, ``metrics.json`` and
``config.json``; ``all`` writes the bundle to ``bundle`` (default ``<out>/bundle``).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from copilot.conventions import SUBSKILLS, WINDOW
from copilot.skills.bundle import DISCRIMINATORS, Bundle, save_bundle
from copilot.skills.features import Normaliser
from trainer.expert_distributions import expert_distributions
from trainer.run_log import RunLog
from trainer.skill_data import DataError, default_holdout, load_labelled, split_by_pilot, stack
from trainer.skill_metrics import classifier_report, discriminator_report
from trainer.skill_plots import plot_confusion
from trainer.skill_report import format_report
from trainer.train_classifier import ClassifierConfig, train_classifier
from trainer.train_discriminator import DiscriminatorConfig, model_inputs, train_discriminator

__all__ = ["SkillsConfig", "PARTS", "quick", "train"]

PARTS = ("classifier", "discriminator", "all")


@dataclass
class SkillsConfig:
    """What `copilot train classifier | discriminator | all` does."""

    data: Path = Path("data")
    """folder with <dataset>.parquet and <dataset>.labels.parquet (expert, novice; progressive, uneven to score)"""
    out: Path = Path("runs/skills")
    """run folder: per-epoch logs, figures, metrics.json"""
    labels: Path | None = None
    """folder with <dataset>.labels.parquet (default: the data folder, where `copilot train hsmm` writes them)"""
    bundle: Path | None = None
    """where `all` writes the bundle (default: <out>/bundle)"""
    seed: int = 0
    """seed of weights, chunk and batch draws"""
    device: str = "cpu"
    """torch device for training: cpu, or cuda when asked for and present"""
    threads: int = 1
    """torch CPU threads; 1 because on a shared 2-core machine 2 threads ran 20x slower (OpenMP waits)"""
    holdout: tuple[str, ...] = ()
    """pilots held out of training and scored (default: the last expert and last novice profile)"""
    eval_stride: int = 5
    """discriminator figures: every this many ticks of each run"""
    classifier: ClassifierConfig = field(default_factory=ClassifierConfig)
    """the classifier's training"""
    discriminator: DiscriminatorConfig = field(default_factory=DiscriminatorConfig)
    """the discriminators' training (all three alike)"""
    progress: bool = True
    """show progress bars"""


def quick(config: SkillsConfig) -> SkillsConfig:
    """The CI smoke budget: a few short epochs of everything, the same pipeline (<= 3 min on 2 cores)."""
    return dataclasses.replace(
        config, eval_stride=25,
        classifier=dataclasses.replace(config.classifier, epochs=3, chunks_per_epoch=192, online_every=25),
        discriminator=dataclasses.replace(config.discriminator, epochs=3, tick_stride=250))


def _device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: no CUDA device is available (torch.cuda.is_available() is False)")
    if name not in ("cpu", "cuda"):
        raise ValueError(f"device must be cpu or cuda, got {name!r}")
    return torch.device(name)


def _optional(config: SkillsConfig, dataset: str) -> list:
    labels = config.labels or config.data
    present = (config.data / f"{dataset}.parquet").is_file() and (labels / f"{dataset}.labels.parquet").is_file()
    return load_labelled(config.data, dataset, labels) if present else []


def train(config: SkillsConfig, part: str = "all") -> dict:
    """Run the pipeline's ``part``; returns the metrics (also in ``<out>/metrics.json``)."""
    if part not in PARTS:
        raise ValueError(f"part must be one of {PARTS}, got {part!r}")
    started = time.perf_counter()
    # --- seed
    device = _device(config.device)
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)

    # --- data, split by pilot
    expert, novice = (load_labelled(config.data, name, config.labels) for name in ("expert", "novice"))
    progressive, uneven = _optional(config, "progressive"), _optional(config, "uneven")
    holdout = config.holdout or default_holdout(expert, novice)
    unknown = set(holdout) - {r.pilot for r in expert + novice}
    if unknown:
        raise DataError(f"held-out pilot(s) {sorted(unknown)} are not in the expert or novice data")
    train_runs, held_runs = split_by_pilot(expert + novice, holdout)
    if not {"expert", "novice"} <= {r.group for r in held_runs} or not {"expert", "novice"} <= {r.group for r in train_runs}:
        raise DataError(f"hold out at least one expert and one novice pilot and train on the rest; got {holdout}")
    train_ticks = stack(train_runs)
    features, errors = Normaliser.fit(train_ticks["xu"]), Normaliser.fit(train_ticks["error"])
    print(f"data: {len(train_runs)} training runs ({len(train_ticks['label'])} ticks) of "
          f"{len({r.pilot for r in train_runs})} pilots; held out {', '.join(holdout)} ({len(held_runs)} runs); "
          f"evaluation only: {len(progressive)} progressive, {len(uneven)} uneven runs")
    config.out.mkdir(parents=True, exist_ok=True)
    stub = {"window": WINDOW, "subskills": list(SUBSKILLS)}  # what evaluation reads of a manifest
    classifier, discriminators = None, {}
    metrics: dict = {"holdout": list(holdout)}

    # --- the classifier
    if part in ("classifier", "all"):
        log = RunLog(config.out, "classifier")
        classifier = train_classifier(config.classifier, train_runs, held_runs, features, log, rng,
                                      device, config.progress)
        log.write()
        metrics["classifier"] = classifier_report(Bundle.from_modules(stub, classifier, {}, features, errors, {}), held_runs,
                                                  config.classifier.online_every)
        plot_confusion(config.out / "confusion.png", {
            f"held-out {g}, vs HSMM labels": np.array(metrics["classifier"][g]["confusion_hsmm"])
            for g in ("expert", "novice")} | {"held-out all, vs designed": np.array(
                metrics["classifier"]["all"]["confusion_designed"])})

    # --- the discriminators
    if part in ("discriminator", "all"):
        held_ticks = stack(held_runs, config.eval_stride)
        for kind in DISCRIMINATORS:
            log = RunLog(config.out, f"discriminator_{kind}")
            normalised = {name: {"inputs": model_inputs(kind, features(t["xu"]), errors(t["error"])),
                                 "label": t["label"], "expert": t["expert"]}
                          for name, t in (("train", train_ticks), ("held", held_ticks))}
            discriminators[kind] = train_discriminator(kind, config.discriminator, normalised["train"],
                                                       normalised["held"], log, rng, device, config.progress)
            log.write()
        bundle = Bundle.from_modules(stub, classifier, discriminators, features, errors, {})
        metrics["discriminators"] = {kind: discriminator_report(bundle, kind, held_ticks, progressive, uneven,
                                                                config.eval_stride) for kind in DISCRIMINATORS}

    # --- the expert distributions and the bundle
    metrics["train_seconds"] = time.perf_counter() - started
    settings = {"part": part, **dataclasses.asdict(config)}
    (config.out / "config.json").write_text(json.dumps(settings, indent=1, default=str) + "\n")
    (config.out / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n")
    print(format_report(metrics))
    if part == "all":
        expert_paths = expert_distributions([r for r in train_runs if r.group == "expert"])
        training = training_manifest(dataclasses.replace(config, holdout=tuple(holdout)))
        folder = save_bundle(config.bundle or config.out / "bundle", classifier, discriminators, features, errors,
                             expert_paths, training=training, metrics=metrics)
        print(f"bundle: {folder}")
    print(f"done in {time.perf_counter() - started:.0f} s; run folder {config.out}")
    return metrics


def training_manifest(config: SkillsConfig) -> dict:
    """The bundle's record of how it was trained: the config without machine-local paths."""
    settings = dataclasses.asdict(config)
    for local in ("data", "labels", "out", "bundle", "progress", "device", "threads"):
        settings.pop(local)
    return json.loads(json.dumps(settings))
