"""Held-out accuracy of the streaming classifier beside the window classifier it replaced, and its speed.

On a bundle's held-out pilots (its manifest's ``training.holdout``), labelled data as
``copilot train hsmm`` writes it: the streaming classifier (every tick, as the co-pilot runs
it) and the window classifier (the last 150 ticks every 5th tick, held), against the HSMM
labels and the designed segments, per group. Then the cost per tick of each on one flight, as
the decision core calls them. Target: streaming within 1 point of the window classifier.

    .venv/bin/python bench/classifier.py --data data/ [--bundle PATH] [--json report.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from copilot.conventions import STATE_DIM
from copilot.skills.bundle import load_bundle
from copilot.skills.window import WindowClassifier
from trainer.skill_data import load_labelled, split_by_pilot
from trainer.skill_metrics import classifier_report
from trainer.skill_report import format_report


def per_tick_ms(classifier, xu: np.ndarray) -> np.ndarray:
    """Thread CPU ms of each ``push`` over one run."""
    spent = np.empty(len(xu))
    for k, row in enumerate(xu):
        start = time.thread_time()
        classifier.push(row[:STATE_DIM], row[STATE_DIM:])
        spent[k] = time.thread_time() - start
    return 1e3 * spent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="folder with expert/novice .parquet and .labels.parquet")
    parser.add_argument("--bundle", default=None, help="model bundle folder (default: the shipped one)")
    parser.add_argument("--every", type=int, default=5, help="the window classifier's call period (default: 5)")
    parser.add_argument("--json", default=None, help="also write the report here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    bundle = load_bundle(args.bundle)
    holdout = bundle.manifest["training"]["holdout"]
    runs = [r for name in ("expert", "novice") for r in load_labelled(args.data, name)]
    held = split_by_pilot(runs, holdout)[1]
    print(f"{len(held)} held-out runs of {', '.join(holdout)}, {sum(len(r.xu) for r in held)} ticks")
    report = classifier_report(bundle, held, args.every)
    print(format_report({"holdout": holdout, "classifier": report}))
    for group in ("expert", "novice", "all"):
        r, w = report[group], report["window"][group]
        gaps = [100 * (r[k] - w[k]) for k in ("accuracy_hsmm", "accuracy_designed")]
        print(f"  {group:<7} streaming minus window: {gaps[0]:+.2f} points vs HSMM, {gaps[1]:+.2f} vs designed  "
              f"{'ok' if min(gaps) >= -1.0 else 'MISSED'} (target >= -1)")
    xu = max(held, key=lambda r: len(r.xu)).xu
    for name, classifier in (("streaming", bundle.streaming(50)), (f"window every {args.every}",
                                                                     WindowClassifier(bundle, 50, args.every))):
        ms = per_tick_ms(classifier, xu)
        print(f"  {name:<16} per tick, thread CPU: mean {ms.mean():.3f} p50 {np.percentile(ms, 50):.3f} "
              f"p99 {np.percentile(ms, 99):.3f} ms over {len(ms)} ticks")
    if args.json:
        with open(args.json, "w") as out:
            json.dump(report, out, indent=1)


if __name__ == "__main__":
    main()
