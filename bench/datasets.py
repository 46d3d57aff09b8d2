"""Wall time of the paper-size `copilot data generate` (target: under 3 minutes on this machine).

Writes all four datasets (expert and novice: 6 pilots x 10 runs x 3 tasks; progressive:
10 levels x 10 runs x 3 tasks; uneven: 3 pilots x 6 runs x 3 tasks) to a temporary folder,
then prints the time, the vehicle-ticks flown per second and the file sizes. The baseline in
the same run is one pilot flying task C alone, to show what the batching buys.

    .venv/bin/python bench/datasets.py
"""

import tempfile
import time
from pathlib import Path

import numpy as np

from sim.profile_files import profile_sets
from sim.tasks import get_task
from trainer.datasets import GenerateConfig, fly, generate
from figures import Figures  # bench/figures.py: the printed figures, kept for the docs

TARGET_S = 180.0


def main() -> None:
    task = get_task("C")
    start = time.perf_counter()
    fly(profile_sets()["expert"][:1], np.zeros(1, int), task, np.random.default_rng(0))
    single = len(task) / (time.perf_counter() - start)

    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        start = time.perf_counter()
        results = generate(GenerateConfig(out=out, progress=False))
        elapsed = time.perf_counter() - start
        rows = sum(len(get_task(e.task)) for _, errors in results.values() for e in errors)
        sizes = {name: path.stat().st_size / 2**20 for name, (path, _) in results.items()}

    runs = {name: len(errors) for name, (_, errors) in results.items()}
    print(f"paper-size generate: {elapsed:.1f} s  (target < {TARGET_S:.0f} s)  runs {runs}")
    print(f"{rows:,} rows = vehicle-ticks, {rows / elapsed:,.0f} vehicle-ticks/s batched")
    print(f"baseline, one vehicle alone: {single:,.0f} vehicle-ticks/s -> batching x{rows / elapsed / single:.0f}")
    print("files, MiB: " + ", ".join(f"{name} {size:.1f}" for name, size in sizes.items()))


if __name__ == "__main__":
    with Figures("datasets"):
        main()
