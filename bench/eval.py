"""Evaluation speed: closed-loop vehicle-ticks/s per core through the decision core, and a campaign's wall time.

The baseline in the same run is the same job under NSC alone (the pilots and the simulator
without the models), so the ratio is what the co-pilot costs per tick. ``--campaign`` also
times the full ``copilot eval all`` campaign (target: <= 20 min on the 2-core machine) and prints
the README's evaluation figures from it (Spearman per task, reductions and assistance per
sub-skill, and where MD-SC differs from SD-SC by paired CIs on the uneven and confusable pilots).

    .venv/bin/python bench/eval.py [--campaign]
"""

import argparse
import tempfile
import time
from pathlib import Path

import torch

from copilot.skills.bundle import load_bundle
from sim.profile_files import get_profile
from trainer.eval_campaign import Job, fly_job
from trainer.eval_report import format_reductions, progression, read_records, summarise, table2
from trainer.eval_stats import compare, stated_differences
from trainer.evaluate import EvalConfig, evaluate

TARGET_S = 20 * 60


def rate(bundle, variants) -> float:
    job = Job("uneven", get_profile("uneven-2"), "C", 0, variants)
    start = time.process_time()
    records = fly_job(job, bundle)
    return sum(len(r.error) for r in records) / (time.process_time() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaign", action="store_true", help="also time the full campaign")
    args = parser.parse_args()
    torch.set_num_threads(1)
    bundle = load_bundle()
    nsc = rate(bundle, ("nsc",))
    for variants in (("md-sc",), ("sd-sc",), ("md-sc-ref",)):
        on = rate(bundle, variants)
        print(f"{variants[0]:<10} {on:7.0f} vehicle-ticks/s per core (CPU time)   nsc alone {nsc:7.0f}   "
              f"co-pilot costs {1e3 / on - 1e3 / nsc:.2f} ms per tick")
    if args.campaign:
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            evaluate(EvalConfig(out=Path(folder), progress=False))
            elapsed = time.perf_counter() - start
            records = read_records(Path(folder))
        print(f"copilot eval all: {elapsed / 60:.1f} min wall (target <= {TARGET_S / 60:.0f} min)")
        # The README's evaluation figures, from this run.
        summaries = [summarise(r) for r in records]
        print("Spearman(assistance, level): " + ", ".join(
            f"{task} {progression(summaries, task).spearman:+.2f}" for task in "ABC"))
        uneven = [r for r in records if r.job.scenario == "uneven"]
        print(format_reductions(table2(uneven, ("nsc", "sd-sc", "md-sc", "md-sc-smooth", "md-sc-argmax"))))
        for scenario in ("uneven", "confusable"):
            mine = [s for s in summaries if s.scenario == scenario]
            print(f"{scenario}: " + stated_differences(compare(mine, "md-sc", "sd-sc"), "md-sc", "sd-sc"))


if __name__ == "__main__":
    main()
