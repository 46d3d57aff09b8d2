"""Sticks against attitude targets through the co-pilot: assisted RMSE and mean alpha per input.

For each profile, ``copilot pilot`` flies the task through ``copilot demo`` (md-sc, the shipped
bundle, the built-in simulator, UDP on 127.0.0.1) twice with the same seed: over
SET_ATTITUDE_TARGET in OFFBOARD (50 Hz) and over MANUAL_CONTROL in STABILIZED as
QGroundControl's joystick sends it (25 Hz, 1/1000 steps) (``trainer.eval_sticks``). Prints per
profile and input the position RMSE over the task, the mean alpha over the session, and the
sticks' RMSE as a ratio of the attitude targets'.

Target: a novice through sticks within 25% of the same novice through attitude targets.
Real time by default (the co-pilot steps on the proxy's wall clock); the flights are flown one
after another, so a busy machine shows in the "late" fallbacks, not in the figures' pairing.

    .venv/bin/python bench/sticks.py [--task C] [--profiles novice-2 uneven-3] [--seed 0] [--speed 1]
"""

from __future__ import annotations

import argparse

from trainer.eval_sticks import TARGET, compare_inputs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="C", help="task to fly (default: C)")
    parser.add_argument("--profiles", nargs="+", default=["novice-2", "uneven-3"],
                        help="pilots (default: novice-2 uneven-3)")
    parser.add_argument("--seed", type=int, default=0, help="the pilots' seed, the same for both inputs (default: 0)")
    parser.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default: 1)")
    args = parser.parse_args()
    print(f"sticks vs attitude targets: task {args.task}, seed {args.seed}, md-sc, speed x{args.speed:g}")
    print("| profile | input | RMSE m | mean alpha | session ticks | sticks / attitude RMSE |")
    print("|---|---|---|---|---|---|")
    for profile in args.profiles:
        flights = compare_inputs(profile, args.task, args.seed, args.speed)
        ratio = flights["manual"].rmse / flights["attitude"].rmse
        for name, f in flights.items():
            cell = f"{ratio:.2f} ({'within' if abs(ratio - 1) <= TARGET else 'OUTSIDE'} {TARGET:.0%})" if name == "manual" else ""
            print(f"| {profile} | {name} ({'/'.join(f.inputs_seen)} in {'/'.join(f.vehicle_modes)}) | {f.rmse:.3f} "
                  f"| {f.mean_alpha:.2f} | {f.session_ticks} | {cell} |")


if __name__ == "__main__":
    main()
