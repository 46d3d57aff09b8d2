"""Sticks against attitude targets through the co-pilot: assisted RMSE and mean alpha per input.

For each profile, the same pilot flies the task twice with the same seed: over SET_ATTITUDE_TARGET
in OFFBOARD (50 Hz) and over MANUAL_CONTROL in STABILIZED as QGroundControl's joystick sends it
(25 Hz, 1/1000 steps), through the co-pilot (md-sc, the shipped bundle) to the built-in vehicle
(``trainer.eval_sticks``); ``--autopilot ardupilot`` flies its ArduCopter flavour instead (GUIDED
and STABILIZE, ArduCopter's semantics). By default in lockstep (the vehicle, the proxy core, the co-pilot and
the pilot exchanging their real frames a 50 Hz tick at a time, no sockets: a busy machine changes
only the MPC's time limit); ``--real-time`` flies ``copilot pilot`` through ``copilot demo`` over
UDP on 127.0.0.1 instead. Prints per profile and input the position RMSE over the task, the mean
alpha over the session, and the sticks' RMSE as a ratio of the attitude targets'.

Target: a novice through sticks within 25% of the same novice through attitude targets.

    .venv/bin/python bench/sticks.py [--task C] [--profiles novice-2 uneven-3] [--seed 0] [--real-time]
        [--autopilot px4|ardupilot]
"""

from __future__ import annotations

import argparse

from trainer.eval_sticks import TARGET, compare_inputs, fly_lockstep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="C", help="task to fly (default: C)")
    parser.add_argument("--profiles", nargs="+", default=["novice-2", "uneven-3"],
                        help="pilots (default: novice-2 uneven-3)")
    parser.add_argument("--seed", type=int, default=0, help="the pilots' seed, the same for both inputs (default: 0)")
    parser.add_argument("--real-time", action="store_true", help="through copilot demo over UDP, in real time")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                        help="the built-in vehicle's flavour (default: px4)")
    args = parser.parse_args()
    if not args.real_time:
        import torch

        from copilot.skills.bundle import load_bundle

        torch.set_num_threads(1)  # as the service runs it
        bundle = load_bundle()
    how = "copilot demo over UDP, real time" if args.real_time else "lockstep"
    print(f"sticks vs attitude targets: task {args.task}, seed {args.seed}, md-sc, {args.autopilot}, {how}")
    print("| profile | input | RMSE m | mean alpha | session ticks | sticks / attitude RMSE |")
    print("|---|---|---|---|---|---|")
    for profile in args.profiles:
        if args.real_time:
            flights = compare_inputs(profile, args.task, args.seed, autopilot=args.autopilot)
        else:
            flights = {i: fly_lockstep(profile, args.task, args.seed, i, bundle, autopilot=args.autopilot)
                       for i in ("attitude", "manual")}
        ratio = flights["manual"].rmse / flights["attitude"].rmse
        verdict = f"{ratio:.2f} ({'within' if abs(ratio - 1) <= TARGET else 'OUTSIDE'} {TARGET:.0%})"
        for name, f in flights.items():
            cell = verdict if name == "manual" else ""
            print(f"| {profile} | {name} ({'/'.join(f.inputs_seen)} in {'/'.join(f.vehicle_modes)}) | {f.rmse:.3f} "
                  f"| {f.mean_alpha:.2f} | {f.session_ticks} | {cell} |")


if __name__ == "__main__":
    main()
