"""An authority that does not chatter: SmoothAuthority settings tried on held-out expert and novice pilots only.

Flies the pilots held out of training (the last expert and the last novice profile; never progressive,
uneven or confusable) on every task under NSC, MD-SC with the paper's step authority, and MD-SC with
each candidate SmoothAuthority setting, every variant of a run meeting the same hand. Prints, per
candidate, the authority-level switches per minute and the share of MD-SC's error reduction against
NSC it gives up. Targets: <= 15 switches / min and <= 10% given up; the candidate meeting both with
the least given up is the one to ship.

    .venv/bin/python bench/authority.py [--runs 2] [--tasks A B C]
"""

import argparse
import itertools

import numpy as np

from sim.profile_files import profile_sets
from sim.tasks import TASK_NAMES
from trainer.eval_campaign import VARIANTS, plan, run_jobs
from trainer.eval_report import summarise

MAX_SWITCHES, MAX_GIVEN_UP = 15.0, 0.10
HYSTERESIS, DWELL_S, SLEW_PER_S = (0.05, 0.1), (0.5, 1.0, 2.0), (1.0,)


def candidates() -> dict[str, dict]:
    """Variant name -> SmoothAuthority fields, registered in VARIANTS so the campaign can fly them."""
    tried = {}
    for hysteresis, dwell, slew in itertools.product(HYSTERESIS, DWELL_S, SLEW_PER_S):
        name = f"smooth h{hysteresis:g} d{dwell:g} s{slew:g}"
        tried[name] = {"hysteresis": hysteresis, "min_dwell_s": dwell, "slew_per_s": slew}
        VARIANTS[name] = {"mode": "md-sc", "authority": "smooth", "tuning": tried[name]}
    return tried


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2, help="runs per pilot per task (default: 2)")
    parser.add_argument("--tasks", nargs="+", default=list(TASK_NAMES), choices=TASK_NAMES)
    args = parser.parse_args()
    sets = profile_sets()
    held_out = [sets["expert"][-1], sets["novice"][-1]]
    tried = candidates()
    jobs = plan("held-out", held_out, args.tasks, args.runs, ("nsc", "md-sc", *tried))
    # One process: the candidates live in this process's VARIANTS.
    summaries = [summarise(r) for r in run_jobs(jobs, workers=1, progress=False)]

    def mean(variant, field):
        return float(np.mean([getattr(s, field) for s in summaries if s.variant == variant]))

    nsc = mean("nsc", "rmse")
    reduction = {v: 1.0 - mean(v, "rmse") / nsc for v in ("md-sc", *tried)}
    print(f"held-out pilots {', '.join(p.name for p in held_out)}; tasks {' '.join(args.tasks)}; {args.runs} runs each; "
          f"NSC error {nsc:.3f} m")
    print(f"{'variant':<24} {'error, m':>8} {'reduction':>9} {'given up':>8} {'switches/min':>12}  targets")
    best = None
    for v in ("md-sc", *tried):
        switches = mean(v, "switches_per_min")
        given_up = 1.0 - reduction[v] / reduction["md-sc"]
        ok = switches <= MAX_SWITCHES and given_up <= MAX_GIVEN_UP
        print(f"{v:<24} {mean(v, 'rmse'):8.3f} {100 * reduction[v]:8.1f}% {100 * given_up:7.1f}% {switches:12.1f}  "
              + ("both met" if ok and v != "md-sc" else ""))
        if ok and v != "md-sc" and (best is None or given_up < best[1]):
            best = (v, given_up)
    print(f"best meeting both (<= {MAX_SWITCHES:g} switches/min, <= {100 * MAX_GIVEN_UP:g}% given up): "
          + (f"{best[0]} {tried[best[0]]}" if best else "none"))


if __name__ == "__main__":
    main()
