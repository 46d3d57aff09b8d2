"""How often an expert is left alone (alpha 1) through the co-pilot, over attitude targets and sticks, and why not.

For each input (SET_ATTITUDE_TARGET in OFFBOARD at 50 Hz; MANUAL_CONTROL in STABILIZED as
QGroundControl's joystick sends it, 25 Hz and 1/1000 steps) the same pilot, task and seed fly
through the co-pilot twice in lockstep (``copilot.testing.fly_lockstep``, the shipped bundle):
unassisted (nsc: the scores are computed, alpha stays 1) and assisted (md-sc). Per flight it
prints the share of the session's ticks at alpha 1, the smoothed score of each sub-skill the
classifier named (mean, and the share of its ticks at or under the 0.7 threshold) and, for the
assisted flight, the conditional discriminator's per-tick D(x, u_h) by the alpha each tick was
flown at: what the co-pilot's own assistance does to how expert the pilot looks. Then, on the
states of the unassisted attitude flight, D under each named sub-skill with the pilot's 50 Hz
command rendered as the stick wire would carry it (quantised to QGroundControl's int16 axes and
decoded with the vehicle's parameters; held for two ticks, as the co-pilot's 50 Hz hold presents a
25 Hz stream; both; held four ticks, a 12.5 Hz stream): the stick signal's own effect on D.

``--sweep`` instead flies experts 1-6 x seeds 0-2 on the task under md-sc twice: through the
MAVLink path in lockstep (sticks, as above) and through the evaluation's offline rollout
(``trainer.eval_campaign.fly_jobs``, run r for seed r: the same profile, another noise draw), and
prints each flight's share at alpha 1: how far the evaluated path and the shipped one agree on
leaving an expert alone. The offline experts fly again reacting ``--extra-delay`` later (one and
two ticks by default), as if their loop had the MAVLink path's latency. ``--bundle`` flies
another bundle (e.g. one trained on other data).

``--real-time N`` also flies ``copilot pilot`` through ``copilot demo``'s service over UDP on
127.0.0.1, N times per input and ``--speed``, with the session ``make demo`` arms, and prints each
flight's share at alpha 1 and whether every frame flown at alpha 1 reached the vehicle byte for byte.

    .venv/bin/python bench/expert_alone.py [--profile expert-1] [--task C] [--seed 1] [--real-time 3 --speed 2 1]
    .venv/bin/python bench/expert_alone.py --sweep [--bundle FOLDER]      # ~2 min
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from copilot.conventions import SCORE_THRESHOLDS, SUBSKILLS
from copilot.skills.features import FEATURE_NAMES

INPUTS = {"attitude": "attitude targets", "manual": "sticks"}
STATE, PILOT = list(FEATURE_NAMES[:12]), ["h_roll", "h_pitch", "h_yaw_rate", "h_thrust"]
FULL = SCORE_THRESHOLDS[-1]  # above it, alpha is 1


def share_alone(alpha) -> float:
    """% of the ticks of an alpha series (a session's column, a run record's array) flown at alpha 1."""
    return 100.0 * float((np.asarray(alpha) == 1.0).mean())


def scores_cell(session) -> str:
    """Per named sub-skill: mean smoothed score / % of its ticks at or under the full-authority threshold."""
    named = session[session["subskill"].notna()]
    return ", ".join(f"{sub} {g['score'].mean():.2f}/{100 * (g['score'] <= FULL).mean():.0f}%"
                     for sub, g in named.groupby("subskill"))


def d_by_alpha(session, bundle) -> str:
    """Mean per-tick D(x, u_h) under the named sub-skill, by the alpha the tick was flown at."""
    named = session[session["subskill"].notna()]
    z = np.array([SUBSKILLS.index(s) for s in named["subskill"]])
    d = bundle.score_ticks("conditional", named[STATE + PILOT].to_numpy(dtype=float), z)
    return ", ".join(f"{a:g}: {d[(named['alpha'] == a).to_numpy()].mean():.2f} ({(named['alpha'] == a).sum()})"
                     for a in sorted(named["alpha"].unique()))


def rendered(u_h: np.ndarray, hold: int, quantise: bool) -> np.ndarray:
    """The 50 Hz command ``u_h`` (n, 4) as the stick wire carries it: each ``hold``-th tick's value held, quantised."""
    from copilot.mavlink.stick_codec import Px4Sticks
    from copilot.mavlink.sticks import PARAM_NAMES, StickParams
    from sim.dynamics import MultirotorParams
    from sim.joystick import joystick_axes
    from sim.vehicle import Vehicle

    p = MultirotorParams()
    table = Vehicle(p).params_table  # the built-in vehicle's own values, as it publishes them
    values = {name: table[name].value for name in PARAM_NAMES}
    params, codec = StickParams.from_params(values), Px4Sticks()
    held = u_h[np.arange(len(u_h)) // hold * hold]
    if not quantise:
        return held
    return np.array([codec.decode(joystick_axes(u, params, p.max_thrust), values, "stabilized", p.max_thrust) for u in held])


def signal_effect(session, bundle) -> None:
    named = session[session["subskill"].notna()]
    z = np.array([SUBSKILLS.index(s) for s in named["subskill"]])
    x, u_h = named[STATE].to_numpy(dtype=float), named[PILOT].to_numpy(dtype=float)
    print("\nthe stick signal alone: D under the named sub-skill on the unassisted attitude flight's states")
    print("| pilot command | " + " | ".join(SUBSKILLS) + " |")
    print("|---|" + "---|" * len(SUBSKILLS))
    for name, hold, quantise in (("50 Hz, as flown", 1, False), ("quantised", 1, True), ("held 2 ticks (25 Hz)", 2, False),
                                 ("held 2 ticks, quantised", 2, True), ("held 4 ticks (12.5 Hz), quantised", 4, True)):
        d = bundle.score_ticks("conditional", np.hstack([x, rendered(u_h, hold, quantise)]), z)
        print(f"| {name} | " + " | ".join(f"{d[z == i].mean():.3f}" for i in range(len(SUBSKILLS))) + " |")


def lockstep(args) -> None:
    import torch

    from copilot.skills.bundle import load_bundle
    from copilot.testing import fly_lockstep

    torch.set_num_threads(1)  # as the service runs it
    bundle = load_bundle()
    print(f"{args.profile}, task {args.task}, seed {args.seed}, lockstep, the shipped bundle")
    print("| input | co-pilot | alpha 1, % of ticks | RMSE m | smoothed score per sub-skill: mean / % <= 0.7 "
          "| D(x, u_h) by alpha flown: mean (ticks) |")
    print("|---|---|---|---|---|---|")
    flown = {}
    for pilot_input, name in INPUTS.items():
        for mode in ("nsc", "md-sc"):
            run = fly_lockstep(args.profile, args.task, args.seed, pilot_input, mode, bundle)
            session = flown[pilot_input, mode] = run.session
            d = d_by_alpha(session, bundle) if mode != "nsc" else ""
            print(f"| {name} | {mode} | {share_alone(session['alpha']):.1f} | {run.report.rmse:.3f} | {scores_cell(session)} | {d} |")
    signal_effect(flown["attitude", "nsc"], bundle)


def slower(profile, extra_s: float):
    """``profile`` reacting ``extra_s`` later in every sub-skill: a loop with that much more latency."""
    from dataclasses import replace

    return replace(profile, handling=tuple(replace(h, delay=h.delay + extra_s) for h in profile.handling))


def sweep(args) -> None:
    import torch

    from copilot.skills.bundle import load_bundle
    from copilot.testing import fly_lockstep
    from sim.profile_files import get_profile
    from trainer.eval_campaign import Job, fly_jobs

    torch.set_num_threads(1)
    bundle = load_bundle(args.bundle)
    experts, seeds, extras = [f"expert-{i}" for i in range(1, 7)], (0, 1, 2), (0.0, *args.extra_delay)
    offline = {extra: fly_jobs([Job("expert", slower(get_profile(e), extra), args.task, seed, ("md-sc",))
                                for e in experts for seed in seeds], bundle) for extra in extras}
    print(f"task {args.task}, md-sc, {args.bundle or 'the shipped bundle'}: % of the session's ticks at alpha 1")
    print("| pilot | seed | MAVLink path, lockstep, sticks | offline rollout (evaluation) | "
          + " | ".join(f"offline, reacting {1000 * e:.0f} ms later" for e in extras[1:]) + " |")
    print("|---|---|---|---|" + "---|" * len(extras[1:]))
    online_all, offline_all = [], {e: [] for e in extras}
    for i, (expert, seed) in enumerate((e, s) for e in experts for s in seeds):
        online = share_alone(fly_lockstep(expert, args.task, seed, "manual", "md-sc", bundle).session["alpha"])
        online_all.append(online)
        for extra in extras:
            offline_all[extra].append(share_alone(offline[extra][i].alpha))
        print(f"| {expert} | {seed} | {online:.1f} | " + " | ".join(f"{offline_all[e][-1]:.1f}" for e in extras) + " |",
              flush=True)
    print(f"| mean (min) | | {np.mean(online_all):.1f} ({min(online_all):.1f}) | "
          + " | ".join(f"{np.mean(v):.1f} ({min(v):.1f})" for v in offline_all.values()) + " |")


def real_time(args) -> None:
    from copilot.testing import assert_byte_identical
    from copilot.testing.service import CopilotService, ServiceOptions

    print(f"\n{args.profile}, task {args.task}, seed {args.seed}, copilot demo over UDP, real time (md-sc)")
    print("| input | speed | alpha 1, % of ticks | frames at alpha 1 | smoothed score per sub-skill | wall s | load |")
    print("|---|---|---|---|---|---|---|")
    for speed in args.speed:
        for pilot_input, name in INPUTS.items():
            for _ in range(args.real_time):
                started = time.monotonic()
                with tempfile.TemporaryDirectory(prefix="expert-alone-") as folder:
                    with CopilotService(folder, ServiceOptions(task=args.task, speed=speed)) as service:
                        start = time.monotonic()
                        flight = subprocess.run([sys.executable, "-m", "copilot.cli", "pilot", "--profile", args.profile,
                                                 "--task", args.task, "--seed", str(args.seed), "--input", pilot_input,
                                                 "--connect", service.pymavlink_url, "--timeout", "300"],
                                                capture_output=True, text=True)
                        run = service.run_between(start, time.monotonic())
                if flight.returncode != 0:
                    said = " / ".join(flight.stdout.strip().splitlines()[-2:])
                    print(f"| {name} | {speed:g}x | the pilot gave up: {said} | | | "
                          f"{time.monotonic() - started:.0f} | {os.getloadavg()[0]:.1f} |", flush=True)
                    continue
                try:
                    assert_byte_identical(run)
                    exact = "byte for byte"
                except AssertionError as error:
                    exact = str(error).splitlines()[0]
                print(f"| {name} | {speed:g}x | {share_alone(run.session['alpha']):.1f} | {exact} | {scores_cell(run.session)} "
                      f"| {time.monotonic() - started:.0f} | {os.getloadavg()[0]:.1f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="expert-1", help="pilot (default: expert-1)")
    parser.add_argument("--task", default="C", help="task (default: C)")
    parser.add_argument("--seed", type=int, default=1, help="the pilot's seed, the same for every flight (default: 1)")
    parser.add_argument("--real-time", type=int, default=0, metavar="N",
                        help="also fly N times per input and speed over UDP in real time (default: 0, lockstep only)")
    parser.add_argument("--speed", type=float, nargs="+", default=[2.0],
                        help="the simulator's speed(s) for --real-time (default: 2, as tests/test_hand_flying.py)")
    parser.add_argument("--sweep", action="store_true",
                        help="experts 1-6 x seeds 0-2: the MAVLink path in lockstep against the offline rollout")
    parser.add_argument("--bundle", default=None, help="model bundle folder for --sweep (default: the shipped one)")
    parser.add_argument("--extra-delay", type=float, nargs="*", default=[0.02, 0.04], metavar="S",
                        help="--sweep also flies the offline experts reacting S later (default: 0.02 0.04, "
                        "one and two ticks: the MAVLink loop's latency)")
    args = parser.parse_args()
    if args.sweep:
        sweep(args)
        return
    lockstep(args)
    if args.real_time:
        real_time(args)


if __name__ == "__main__":
    main()
