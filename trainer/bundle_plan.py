"""Upgrade a format-1 bundle to format 2 in place: add each task's plan, no retraining.

Format 2's ``expert.npz`` holds ``<task>_subskill``, the designed sub-skill per tick of the
task (``sim.tasks``), which ``md-sc-plan`` conditions on. Format 1 lacks it; the models and
the expert distributions stay as they were, only ``expert.npz`` and the manifest (format
version, sha256) are rewritten. A task whose length no longer matches the bundle's expert
distribution is refused: that bundle was trained on other tasks and needs retraining.

    python -m trainer.bundle_plan copilot/skills/default_bundle
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from copilot.skills.bundle import (
    CLASSIFIER_FILE, DISCRIMINATORS, EXPERT_FILE, FORMAT_VERSION, BundleError, ExpertDistribution, load_bundle,
    read_manifest, save_expert, write_manifest)
from sim.tasks import get_task

__all__ = ["add_plans"]


def add_plans(folder: str | Path) -> Path:
    """Rewrite ``folder`` (a format-1 bundle) as format 2 with the tasks' plans; returns it, loaded-checked."""
    folder = Path(folder)
    manifest = read_manifest(folder, format_version=1)
    with np.load(folder / EXPERT_FILE, allow_pickle=False) as arrays:
        stored = {name: arrays[name] for name in arrays.files}
    expert = {}
    for task in manifest["tasks"]:
        mean, cov, yaw = (stored[f"{task}_{part}"] for part in ("mean", "cov", "yaw"))
        designed = get_task(task).subskill
        if len(designed) != len(mean):
            raise BundleError(f"task {task} has {len(designed)} ticks, the bundle's expert distribution "
                              f"{len(mean)}: the bundle was trained on other tasks (retrain it)")
        expert[task] = ExpertDistribution(mean, cov, yaw, designed.astype(np.int8))
    save_expert(folder / EXPERT_FILE, expert)
    files = [CLASSIFIER_FILE, EXPERT_FILE, *(f"{name}.safetensors" for name in DISCRIMINATORS)]
    write_manifest(folder, {**manifest, "format_version": FORMAT_VERSION}, files)
    load_bundle(folder)
    return folder


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a format-1 model bundle folder")
    add_plans(parser.parse_args(argv).folder)


if __name__ == "__main__":
    main()
