"""Evaluation speed: closed-loop vehicle-ticks/s per core through the decision core, and a campaign's wall time.

The baseline in the same run is the same job under NSC alone (the pilots and the simulator
without the models), so the ratio is what the co-pilot costs per tick.

``--campaign`` times ``copilot eval all`` on a subset (task A, every variant, progressive levels
1/4/7/10, one run of each pilot), on
every core, twice in the same run: the per-run path (``batch`` 0: each decision core steps
alone, as before lockstep batches) and the lockstep batches; it prints both wall times, their
ratio, and whether both wrote the same results. ``--full`` also times the whole campaign
(target: <= 8 min on the 2-core machine) and prints the README's evaluation figures from it
(Spearman per task, reductions and assistance per sub-skill, and where MD-SC differs from SD-SC
by paired CIs on the uneven and confusable pilots).

    .venv/bin/python bench/eval.py [--campaign] [--full]
"""

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
import torch
from figures import Figures

from copilot.skills.bundle import load_bundle
from sim.profile_files import get_profile
from trainer.eval_campaign import Job, fly_job
from trainer.eval_report import format_reductions, progression, read_records, summarise, table2
from trainer.eval_stats import compare, stated_differences
from trainer.evaluate import EvalConfig, evaluate

TARGET_S = 8 * 60
SUBSET = EvalConfig(tasks=("A",), levels=(1, 4, 7, 10), progress=False, fig4=("A", "uneven-2", 0),
                    runs=dict.fromkeys(("progressive", "uneven", "confusable", "expert"), 1))


def rate(bundle, variants) -> float:
    job = Job("uneven", get_profile("uneven-2"), "C", 0, variants)
    start = time.process_time()
    records = fly_job(job, bundle)
    return sum(len(r.error) for r in records) / (time.process_time() - start)


def timed_campaign(config: EvalConfig, folder: Path) -> float:
    """Wall seconds of ``evaluate(config)`` into ``folder``."""
    start = time.perf_counter()
    evaluate(dataclasses.replace(config, out=folder))
    return time.perf_counter() - start


def campaign_subset() -> None:
    with tempfile.TemporaryDirectory() as folder:
        per_run, batched = Path(folder, "per-run"), Path(folder, "batched")
        before = timed_campaign(dataclasses.replace(SUBSET, batch=0), per_run)
        after = timed_campaign(SUBSET, batched)
        same = all(pq.read_table(per_run / name).to_pandas().equals(pq.read_table(batched / name).to_pandas())
                   for name in ("runs.parquet", "ticks.parquet"))  # pandas: NaN scores equal (Arrow's: never)
        runs = pq.read_metadata(batched / "runs.parquet").num_rows
    print(f"copilot eval all on a subset ({runs} runs of task A, every core): per-run path {before:.0f} s, "
          f"lockstep batches of {SUBSET.batch} jobs {after:.0f} s: {before / after:.2f}x faster; "
          f"same results: {'yes' if same else 'NO'}")


def full_campaign() -> None:
    with tempfile.TemporaryDirectory() as folder:
        elapsed = timed_campaign(EvalConfig(progress=False), Path(folder))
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaign", action="store_true",
                        help="also time a subset of the campaign, per-run path against lockstep batches")
    parser.add_argument("--full", action="store_true", help="also time the full campaign")
    args = parser.parse_args()
    torch.set_num_threads(1)
    bundle = load_bundle()
    nsc = rate(bundle, ("nsc",))
    for variants in (("md-sc",), ("sd-sc",), ("md-sc-ref",)):
        on = rate(bundle, variants)
        print(f"{variants[0]:<10} {on:7.0f} vehicle-ticks/s per core (CPU time)   nsc alone {nsc:7.0f}   "
              f"co-pilot costs {1e3 / on - 1e3 / nsc:.2f} ms per tick")
    if args.campaign:
        campaign_subset()
    if args.full:
        full_campaign()


if __name__ == "__main__":
    with Figures("eval"):
        main()
