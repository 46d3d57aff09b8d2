"""`copilot` command line: one entry point, one subcommand per job.

Each subcommand is a ``_cmd_<name>(sub)`` function that adds its parser and sets
``func``; heavy modules (torch, the simulator, the proxy) are imported inside the
handler so ``copilot --help`` stays instant.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from copilot.conventions import TASKS

COMMANDS: list = []

# trainer.datasets.DATASETS, spelled out so `copilot --help` imports neither pyarrow nor numpy;
# tests/test_datasets.py checks that it and sim.tasks.TASK_NAMES agree with ours.
DATASETS = ("expert", "novice", "progressive", "uneven")


def _fail(command: str, error) -> int:
    """Say why ``command`` cannot go on, as argparse does, and give its exit status 2."""
    print(f"{command}: error: {error}", file=sys.stderr)
    return 2


def command(register):
    """Add a subcommand registration function to the CLI."""
    COMMANDS.append(register)
    return register


@command
def _cmd_data(sub) -> None:
    parser = sub.add_parser("data", help="generate the demonstration datasets; plot the tasks")
    actions = parser.add_subparsers(dest="data_command", required=True, metavar="ACTION")
    generate = actions.add_parser(
        "generate",
        help="fly the synthetic pilots on tasks A-C and write expert/novice/progressive/uneven Parquet files",
        description="Fly every pilot profile of each dataset on the tasks in closed loop (batched) and "
        "write <out>/<dataset>.parquet (schema: trainer/datasets.py). Prints tracking-error sanity tables.",
    )
    generate.add_argument("--out", default="data", help="output folder (default: data/)")
    generate.add_argument("--seed", type=int, default=0, help="seed of the pilots' noise (default: 0)")
    generate.add_argument(
        "--datasets", nargs="+", default=None, metavar="NAME",
        help=f"which datasets to write: {', '.join(DATASETS)} or a group of --profiles (default: all of them)",
    )
    _profiles_option(generate)
    generate.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS,
                          help="which tasks each pilot flies (default: A B C)")
    generate.add_argument("--runs", type=_count, default=None,
                          help="runs per pilot per task for every dataset (default: the paper's, 10; uneven 6)")
    generate.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    generate.set_defaults(func=_data_generate)
    plot = actions.add_parser("plot-tasks", help="draw tasks A-C in 3D, coloured by designed sub-skill (paper Fig. 2)")
    plot.add_argument("--out", default="data/tasks.png", help="image file to write (default: data/tasks.png)")
    plot.set_defaults(func=_data_plot_tasks)
    pilots = actions.add_parser(
        "plot-pilots", help="where each uneven pilot's weakness shows: command noise per sub-skill and channel, RMSE",
        description="Fly an expert-like baseline and each profile of a group (default: the uneven pilots) on "
        "tasks A-C, then draw per sub-skill the command noise in each channel relative to the baseline's and "
        "the tracking error, weak sub-skills marked.")
    pilots.add_argument("--out", default="data/pilots.png", help="image file to write (default: data/pilots.png)")
    pilots.add_argument("--group", default="uneven", help="profile group to draw (default: uneven)")
    pilots.add_argument("--baseline", default="progressive-10", help="expert-like reference (default: progressive-10)")
    pilots.add_argument("--repeats", type=_count, default=3, help="runs per profile per task (default: 3)")
    _profiles_option(pilots)
    pilots.set_defaults(func=_data_plot_pilots)


def _count(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


def _data_generate(args) -> int:
    import time
    from pathlib import Path

    from trainer.datasets import GenerateConfig, format_against_paper, format_errors, generate

    extra = args.profiles or ()
    datasets = args.datasets or list(DATASETS) + [g for g in dict.fromkeys(p.group for p in extra) if g not in DATASETS]
    config = GenerateConfig(
        out=Path(args.out), seed=args.seed, datasets=tuple(datasets), tasks=tuple(args.tasks),
        runs=args.runs, progress=not args.no_progress, profiles=tuple(extra),
    )
    start = time.perf_counter()
    try:
        results = generate(config)
    except ValueError as error:
        return _fail("copilot data generate", error)
    elapsed = time.perf_counter() - start
    for name, (path, errors) in results.items():
        print(f"\n{name}: {len(errors)} runs -> {path}   position RMSE, m, mean (std) over runs")
        print(format_errors(errors, by="group" if name in ("expert", "novice") else "pilot"))
        if name == "uneven":
            print("\nuneven pilots pooled (as paper Table 2 pools them), no assistance:")
            print(format_against_paper(errors))
    if "expert" in results and "novice" in results:
        mean = {name: sum(e.rmse for e in results[name][1]) / len(results[name][1]) for name in ("expert", "novice")}
        print(f"\nnovice / expert position RMSE: {mean['novice']:.3f} / {mean['expert']:.3f} m "
              f"= {mean['novice'] / mean['expert']:.1f}x")
    print(f"\ngenerated {sum(len(e) for _, e in results.values())} runs in {elapsed:.1f} s")
    return 0


def _data_plot_pilots(args) -> int:
    from sim.profile_files import get_profile, profile_sets
    from trainer.pilot_report import measure, plot_pilots

    extra = args.profiles or ()
    sets = profile_sets(extra)
    if args.group not in sets:
        return _fail("copilot data plot-pilots", f"no profile group {args.group!r} (groups: {', '.join(sets)})")
    try:
        baseline = get_profile(args.baseline, extra)
    except ValueError as error:
        return _fail("copilot data plot-pilots", error)
    signature = measure((baseline, *sets[args.group]), repeats=args.repeats)
    print(f"wrote {plot_pilots(args.out, signature, baseline.name)}")
    return 0


def _data_plot_tasks(args) -> int:
    from trainer.plots import plot_tasks

    print(f"wrote {plot_tasks(args.out)}")
    return 0


@command
def _cmd_train(sub) -> None:
    parser = sub.add_parser("train", help="offline training steps (hsmm: sub-skill labels of the datasets)")
    actions = parser.add_subparsers(dest="train_command", required=True, metavar="ACTION")
    hsmm = actions.add_parser(
        "hsmm",
        help="segment the expert demos with the HSMM and label every dataset with named sub-skills",
        description="Gibbs-sample the explicit-duration HSMM (paper II.B, III.B) on the expert runs until "
        "its log-likelihood converges, name its states by majority overlap with the expert runs' designed "
        "segments, Viterbi-label every dataset and print the frame-level agreement. Writes "
        "<out>/<dataset>.labels.parquet and <out>/hsmm/{params.npz,model.json,labels.png} "
        "(see trainer/labels.py).",
    )
    hsmm.add_argument("--data", default="data", help="folder with <dataset>.parquet (default: data/)")
    hsmm.add_argument("--out", default=None, help="output folder (default: the --data folder)")
    hsmm.add_argument("--datasets", nargs="+", default=["expert", "novice"],
                      choices=DATASETS,
                      help="datasets to label; the HSMM learns on expert only (default: expert novice)")
    hsmm.add_argument("--features", nargs="+", default=None, metavar="NAME",
                      help="[x, u] columns or derived features (forward_speed right_speed speed along_accel "
                      "vertical_speed turn_rate) the HSMM sees (default: forward_speed right_speed vd roll pitch "
                      "p q r roll_cmd pitch_cmd yaw_rate_cmd thrust along_accel)")
    hsmm.add_argument("--smooth", type=int, default=50,
                      help="frames of the centred moving mean applied to the features before pooling "
                      "(default: 50, i.e. 1 s; 1: none)")
    hsmm.add_argument("--stride", type=int, default=10,
                      help="frames pooled (block mean) into one HSMM observation (default: 10, i.e. 5 Hz)")
    hsmm.add_argument("--seed", type=int, default=0, help="seed of the first Gibbs chain (default: 0)")
    hsmm.add_argument("--chains", type=int, default=3,
                      help="independent Gibbs chains (seeds SEED, SEED+1, ...); the one with the highest final "
                      "log-likelihood is kept (default: 3)")
    hsmm.add_argument("--max-states", type=int, default=20, help="weak-limit number of states (default: 20)")
    hsmm.add_argument("--trunc", type=int, default=50,
                      help="longest segment, in observations (default: 50, i.e. 10 s at stride 10)")
    hsmm.add_argument("--dur-prior", nargs=2, type=float, default=[30.0, 1.0], metavar=("ALPHA0", "BETA0"),
                      help="Gamma(shape, rate) prior of the Poisson duration rates, in observations (default: 30 1)")
    hsmm.add_argument("--select", nargs="*", default=None, metavar="ALPHA0,BETA0",
                      help="constrained model selection of the duration prior: fit each candidate and keep "
                      "the most accurate on the expert runs among those naming all five sub-skills; "
                      "without values, the grid 5,1 15,1 30,1 1,0.06")
    hsmm.add_argument("--max-sweeps", type=int, default=300, help="Gibbs sweeps at most (default: 300)")
    hsmm.add_argument("--min-sweeps", type=int, default=30, help="Gibbs sweeps at least (default: 30)")
    hsmm.add_argument("--tol", type=float, default=2e-3,
                      help="convergence: change of the mean log-likelihood between the last two windows of "
                      "10 sweeps, nats per observation (default: 0.002)")
    hsmm.add_argument("--trace-every", type=int, default=10,
                      help="print the convergence trace every N sweeps (default: 10; 0: never)")
    hsmm.add_argument("--no-figure", action="store_true", help="do not draw <out>/hsmm/labels.png")
    hsmm.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    hsmm.set_defaults(func=_train_hsmm)
    for part, what in (
        ("classifier", "the LSTM sub-skill classifier (paper II.C)"),
        ("discriminator", "the conditional, unconditioned (SD-SC) and reference-aware discriminators (paper II.D)"),
        ("all", "the classifier, the three discriminators and the expert distributions, into a model bundle"),
    ):
        action = actions.add_parser(
            part, help=f"train {what}",
            description=f"Train {what} on the HSMM-labelled expert and novice datasets, holding whole pilots "
            "out, and print every figure on them (and on the progressive and uneven sets when labelled). "
            "Writes per-epoch losses/metrics (CSV, JSON), loss curves and the confusion matrix (PNG) and "
            "metrics.json to --out; `all` also writes the bundle (see trainer/train_skills.py).",
        )
        _skills_options(action)
        action.set_defaults(func=_train_skills, part=part)


def _skills_options(parser) -> None:
    parser.add_argument("--data", default="data",
                        help="folder with <dataset>.parquet and .labels.parquet (default: data/)")
    parser.add_argument("--labels", default=None,
                        help="folder with <dataset>.labels.parquet, if not --data (`copilot train hsmm --out`)")
    parser.add_argument("--out", default="runs/skills", help="run folder (default: runs/skills)")
    parser.add_argument("--bundle", default=None,
                        help="where `all` writes the bundle (default: <out>/bundle; the shipped one is "
                        "copilot/skills/default_bundle)")
    parser.add_argument("--seed", type=int, default=0, help="seed of weights and sampling (default: 0)")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="torch device (default: cpu)")
    parser.add_argument("--threads", type=_count, default=1,
                        help="torch CPU threads (default: 1; 2 threads collapse when other jobs share the cores)")
    parser.add_argument("--holdout", nargs="+", default=None, metavar="PILOT",
                        help="pilots held out of training (default: the last expert and last novice profile)")
    parser.add_argument("--quick", action="store_true", help="smoke-test budget: a few short epochs (<= 3 min)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")


def _train_skills(args) -> int:
    from pathlib import Path

    from trainer.train_skills import SkillsConfig, quick, train

    config = SkillsConfig(
        data=Path(args.data), labels=Path(args.labels) if args.labels else None, out=Path(args.out),
        bundle=Path(args.bundle) if args.bundle else None,
        seed=args.seed, device=args.device, threads=args.threads, holdout=tuple(args.holdout or ()),
        progress=not args.no_progress)
    try:
        train(quick(config) if args.quick else config, args.part)
    except (ValueError, FileNotFoundError) as error:
        return _fail(f"copilot train {args.part}", error)
    return 0


def _train_hsmm(args) -> int:
    import dataclasses
    from pathlib import Path

    from trainer.labels import DEFAULT_HSMM, SELECTION_GRID, LabelConfig, label_datasets

    try:
        select = () if args.select is None else tuple(
            tuple(float(v) for v in c.split(",")) for c in args.select) or SELECTION_GRID
        if any(len(c) != 2 for c in select):
            raise ValueError("--select candidates are ALPHA0,BETA0 pairs")
        hsmm = dataclasses.replace(
            DEFAULT_HSMM, max_states=args.max_states, trunc=args.trunc, dur_alpha0=args.dur_prior[0],
            dur_beta0=args.dur_prior[1], max_sweeps=args.max_sweeps, min_sweeps=args.min_sweeps, tol=args.tol)
        extra = {"features": tuple(args.features)} if args.features else {}
        config = LabelConfig(
            data=Path(args.data), out=Path(args.out) if args.out else None, datasets=tuple(args.datasets),
            smooth=args.smooth, stride=args.stride, seed=args.seed, chains=args.chains, hsmm=hsmm, select=select,
            progress=not args.no_progress,
            trace_every=args.trace_every, figure=not args.no_figure, **extra)
        label_datasets(config)
    except (ValueError, FileNotFoundError) as error:
        return _fail("copilot train hsmm", error)
    return 0


@command
def _cmd_bundle(sub) -> None:
    parser = sub.add_parser("bundle", help="inspect a skill-model bundle")
    actions = parser.add_subparsers(dest="bundle_command", required=True, metavar="ACTION")
    show = actions.add_parser("show", help="check a bundle (format, names, hashes, shapes) and print its manifest "
                              "and metrics", description="Load the bundle folder with every check the service "
                              "applies and print its manifest, training config and metrics.")
    show.add_argument("path", nargs="?", default=None, help="bundle folder (default: the one shipped in the package)")
    show.set_defaults(func=_bundle_show)


def _bundle_show(args) -> int:
    from copilot.skills.bundle import BundleError, describe, load_bundle
    from trainer.skill_report import format_report

    try:
        bundle = load_bundle(args.path)
        print(describe(bundle))
        if bundle.manifest.get("metrics"):
            print(format_report(bundle.manifest["metrics"]))
    except BundleError as error:
        return _fail("copilot bundle show", error)
    return 0


@command
def _cmd_pilot(sub) -> None:
    parser = sub.add_parser(
        "pilot",
        help="fly a task as a synthetic pilot over MAVLink (through the proxy or straight at the sim)",
        description="Fly task A, B or C as one of the synthetic pilot profiles over MAVLink: arm, switch "
        "to OFFBOARD, take off to the task's start, stream SET_ATTITUDE_TARGET at the vehicle's "
        "telemetry rate (50 Hz), then land and disarm; with --input manual, the same pilot on a "
        "gamepad as QGroundControl sends it: MANUAL_CONTROL at 25 Hz in STABILIZED. Prints the "
        "tracking error; exits 1 if the flight failed.",
    )
    parser.add_argument("--profile", default="novice-2",
                        help="pilot profile: expert-1..6, novice-1..6, progressive-1..10, uneven-1..3, or one of "
                        "--profiles (default: novice-2; `copilot pilots list` shows them)")
    _profiles_option(parser)
    parser.add_argument("--task", choices=TASKS, default="C", help="task to fly (default: C)")
    parser.add_argument("--connect", type=_link, default="udpin:0.0.0.0:14540",
                        help="udpin:HOST:PORT (listen for a vehicle that sends to us, as a MAVSDK app does; "
                        "`copilot demo` and `copilot sim` send to 14540), udpout:HOST:PORT (send to a listening "
                        "proxy or sim), tcp:/tcpin: likewise (default: udpin:0.0.0.0:14540)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pilot's noise (default: 0)")
    parser.add_argument("--system-id", type=_system_id, default=255,
                        help="our MAVLink system id (default: 255, like a ground station)")
    parser.add_argument("--target-system", type=_system_id, default=None,
                        help="fly only the vehicle with this system id (default: the first that beats)")
    parser.add_argument("--timeout", type=_positive, default=None,
                        help="give the flight up after this many wall seconds (default: never)")
    parser.add_argument("--copilot-api", default=None, metavar="URL",
                        help="the co-pilot's REST API (e.g. http://127.0.0.1:8000): start its session clock when "
                        "the task begins, so it assists a trainee who never holds still at the start")
    parser.add_argument("--trainee", default=None, metavar="NAME",
                        help="the trainee's name for that session, as `copilot progress` lists it "
                        "(default: the profile's name)")
    parser.add_argument("--input", choices=("attitude", "manual"), default="attitude",
                        help="attitude: SET_ATTITUDE_TARGET in OFFBOARD at 50 Hz; manual: MANUAL_CONTROL sticks in "
                        "STABILIZED as QGroundControl's joystick sends them (25 Hz, 1/1000 steps) (default: attitude)")
    parser.add_argument("--key", metavar="FILE", default=None,
                        help="sign every frame with this MAVLink 2 signing key file (64 hex digits or 32 raw bytes, "
                        "owner-only), for a co-pilot started with --pilot-key (and --require-signing)")
    parser.set_defaults(func=_pilot)


def _profiles_option(parser) -> None:
    parser.add_argument("--profiles", type=_profiles_file, default=None, metavar="FILE",
                        help="a TOML file of your own pilot profiles (schema: README, `copilot pilots show NAME`)")


def _profiles_file(text: str):
    from sim.profile_files import load_profiles

    try:
        return load_profiles(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _pilot(args) -> int:
    import asyncio

    from copilot.mavlink.signing import load_key
    from sim.pilot_endpoint import fly_session
    from sim.pilot_session import PilotSession
    from sim.profile_files import get_profile
    from sim.tasks import get_task

    try:
        profile = get_profile(args.profile, args.profiles or ())
        key = load_key(args.key) if args.key else None
    except ValueError as error:  # an unknown profile, a key file not to use
        return _fail("copilot pilot", error)
    session = PilotSession(profile, get_task(args.task), seed=args.seed, target_system=args.target_system,
                           input=args.input)
    report = asyncio.run(fly_session(session, args.connect, system_id=args.system_id, timeout=args.timeout,
                                     copilot_api=args.copilot_api, trainee=args.trainee, key=key))
    print(report.summary())
    return 1 if report.error else 0


@command
def _cmd_pilots(sub) -> None:
    parser = sub.add_parser("pilots", help="list the synthetic pilot profiles, or show one as TOML")
    actions = parser.add_subparsers(dest="pilots_command", required=True, metavar="ACTION")
    listing = actions.add_parser("list", help="every profile by group, with its weak sub-skills")
    _profiles_option(listing)
    listing.set_defaults(func=_pilots_list)
    show = actions.add_parser("show", help="one profile in the TOML format of --profiles files")
    show.add_argument("name", help="profile name, e.g. novice-2")
    _profiles_option(show)
    show.set_defaults(func=_pilots_show)


def _pilots_list(args) -> int:
    from sim.profile_files import profile_sets

    sets = profile_sets(args.profiles or ())
    width = max([16] + [len(p.name) + 2 for profiles in sets.values() for p in profiles])  # one column for all
    for group, profiles in sets.items():
        print(f"{group}:")
        for p in profiles:
            level = f"level {p.level:2d}  " if p.level else ""
            print(f"  {p.name:<{width}}{level}weak: {', '.join(p.weak_subskills) or '-'}")
    return 0


def _pilots_show(args) -> int:
    from sim.profile_files import dump_profiles, get_profile

    try:
        print(dump_profiles([get_profile(args.name, args.profiles or ())]), end="")
    except ValueError as error:
        return _fail("copilot pilots show", error)
    return 0


@command
def _cmd_eval(sub) -> None:
    parser = sub.add_parser(
        "eval", help="evaluate the co-pilot on the progressive, uneven and confusable pilots (paper Fig. 3, "
        "Table 2, Fig. 4; paired CIs, targeting)",
        description="Fly the evaluation pilots in closed loop through the shipped decision core under each "
        "variant (nsc, sd-sc, md-sc, ...), with the same pilots and seeds for every variant, and write "
        "<out>/report.md with the tables and figures, the PNGs and runs/ticks Parquet files.")
    parser.add_argument("scenario", choices=("progressive", "uneven", "confusable", "all"), nargs="?", default="all",
                        help="which scenario to run (default: all)")
    parser.add_argument("--over-mavlink", action="store_true",
                        help="instead: fly uneven-3 on task A through copilot demo and copilot pilot over UDP "
                        "in real time and compare it with the offline rollout (exit 1 if outside the tolerance)")
    parser.add_argument("--out", default="runs/eval", help="output folder (default: runs/eval)")
    parser.add_argument("--bundle", default=None, help="model bundle folder (default: the shipped one)")
    parser.add_argument("--modes", nargs="+", default=None, metavar="VARIANT",
                        help="variants the uneven scenario compares (default: all; nsc always flies)")
    parser.add_argument("--runs", type=_count, default=None,
                        help="runs per profile per task (default: progressive 10, uneven 6, confusable 4, "
                        "expert reference 2)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, help="tasks (default: A B C)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pilots' noise (default: 0)")
    parser.add_argument("--workers", type=_count, default=None, help="processes (default: every core)")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run on a Ray cluster: auto, ray://HOST:PORT, or local (needs the [ray] extra)")
    parser.add_argument("--quick", action="store_true",
                        help="a tiny campaign for CI: 1 run, task A, levels 1/4/7/10, nsc/sd-sc/md-sc")
    parser.add_argument("--report-only", action="store_true",
                        help="rewrite <out>/report.md from the results already there, without flying")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    _profiles_option(parser)
    parser.set_defaults(func=_eval)


def _eval(args) -> int:
    import dataclasses
    from pathlib import Path

    if args.over_mavlink:
        from trainer.eval_mavlink import TOLERANCE, compare_over_mavlink

        comparison = compare_over_mavlink(bundle=args.bundle)
        print(comparison.table())
        print(f"tolerance: |MAVLink - offline mean| <= share * offline mean + floor, (share, floor) = {TOLERANCE}")
        return 0 if comparison.ok else 1

    from trainer.evaluate import SCENARIOS, EvalConfig, evaluate, report_again

    config = EvalConfig(
        scenarios=SCENARIOS if args.scenario == "all" else (args.scenario,), out=Path(args.out),
        bundle=Path(args.bundle) if args.bundle else None, tasks=tuple(args.tasks), seed=args.seed,
        workers=args.workers, ray=args.ray, progress=not args.no_progress, profiles=tuple(args.profiles or ()))
    if args.modes:
        config = dataclasses.replace(config, variants=tuple(args.modes))
    if args.quick:
        config = dataclasses.replace(config, tasks=("A",), runs=dict.fromkeys(config.runs, 1), levels=(1, 4, 7, 10),
                                     variants=args.modes and tuple(args.modes) or ("nsc", "sd-sc", "md-sc"),
                                     fig4=("A", "uneven-2", 0))
    if args.runs:
        config = dataclasses.replace(config, runs=dict.fromkeys(config.runs, args.runs))
    try:
        report = report_again(config) if args.report_only else evaluate(config)
    except ValueError as error:
        return _fail("copilot eval", error)
    print(f"wrote {report}")
    return 0


@command
def _cmd_sim(sub) -> None:
    parser = sub.add_parser(
        "sim",
        help="run the simulated PX4 quadrotor as a MAVLink vehicle",
        description="Run the built-in 6-DOF multirotor as a PX4-flavoured MAVLink vehicle (system 1, "
        "component 1 by default). Like PX4 SITL it sends to 127.0.0.1:14550 (QGroundControl) and "
        "127.0.0.1:14540 (MAVSDK) unless links are given. Stops cleanly on Ctrl-C or SIGTERM.",
    )
    parser.add_argument(
        "--link", action="append", metavar="URL", type=_link,
        help="connection string, repeatable: udpin:HOST:PORT (listen; port 0 picks one), udpout:HOST:PORT "
        "(send to a listener), tcpin:HOST:PORT (TCP server) (default: udpout:127.0.0.1:14550 and "
        "udpout:127.0.0.1:14540)",
    )
    parser.add_argument("--speed", type=_positive, default=1.0,
                        help="simulated seconds per wall second (default: 1, real time at 50 Hz)")
    parser.add_argument("--lockstep", action="store_true",
                        help="advance one 20 ms tick per SET_ATTITUDE_TARGET received, for fast deterministic "
                        "scripted flights; the clock runs free (times --speed) while no setpoints come")
    parser.add_argument("--system-id", type=_system_id, default=1, help="MAVLink system id of the vehicle (default: 1)")
    parser.add_argument("--home", type=_lat_lon_alt, default="47.397742,8.545594,488.0", metavar="LAT,LON,ALT",
                        help="geodetic origin of the local frame, deg, deg, m AMSL (default: PX4 SITL's, Zurich)")
    parser.set_defaults(func=_sim)


def _sim(args) -> int:
    from sim.endpoint import DEFAULT_LINKS, serve
    from sim.vehicle import Home

    serve(args.link or list(DEFAULT_LINKS), speed=args.speed, lockstep=args.lockstep,
          system_id=args.system_id, home=Home(*args.home))
    return 0




def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _system_id(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"must be 1..255, got {text}")
    return value


def _lat_lon_alt(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}")
    return tuple(float(p) for p in parts)


@command
def _cmd_proxy(sub) -> None:
    parser = sub.add_parser(
        "proxy",
        help="run the MAVLink proxy between pilots (GCS, MAVSDK, scripts) and a vehicle",
        description="Forward MAVLink between pilot-side links and one vehicle link, unchanged except "
        "SET_ATTITUDE_TARGET, which the co-pilot blends with its MPC assist at the authority the skill "
        "scores give (--mode). Serves the REST API (--api). Defaults follow PX4 "
        "SITL: QGroundControl (UDP 14550) and MAVSDK apps (UDP 14540) need no configuration, and the "
        "vehicle is the built-in simulator started with `copilot sim --link udpout:127.0.0.1:14580`.",
    )
    parser.add_argument("--vehicle", default="udpin:127.0.0.1:14580", type=_link, metavar="URL",
                        help="the vehicle's connection string (default: udpin:127.0.0.1:14580, where "
                        "`copilot sim --link udpout:127.0.0.1:14580` sends)")
    _proxy_options(parser)
    parser.set_defaults(func=_proxy)


@command
def _cmd_demo(sub) -> None:
    parser = sub.add_parser(
        "demo",
        help="start the simulator, the proxy, the co-pilot and its API together and print how to connect",
        description="Run the built-in simulated PX4 quadrotor behind the MAVLink co-pilot (md-sc, the shipped "
        "bundle, a session armed on task C) and its REST API in one process. Fly it with "
        "`copilot pilot`, QGroundControl, MAVProxy or a MAVSDK app as printed; Ctrl-C stops.",
    )
    _proxy_options(parser, default_task="C")
    parser.add_argument("--speed", type=_positive, default=1.0,
                        help="simulated seconds per wall second (default: 1, real time)")
    parser.set_defaults(func=_demo)


def _proxy_options(parser, default_task: str | None = None) -> None:
    parser.add_argument("--pilot", action="append", type=_link, metavar="URL",
                        help="a pilot-side connection string (udpin:, udpout:, tcpin:, tcp:HOST:PORT), repeatable "
                        "(default: udpout:127.0.0.1:14550 and udpout:127.0.0.1:14540, where QGroundControl "
                        "and MAVSDK apps listen)")
    parser.add_argument("--tlog", metavar="PATH", help="record every frame, both directions, to this .tlog")
    parser.add_argument("--max-thrust", type=_positive, default=None, metavar="N",
                        help="vehicle thrust at normalised thrust 1.0, newtons (default: the simulator's, 29.43)")
    parser.add_argument("--stats-every", type=float, default=10.0, metavar="S",
                        help="log the per-endpoint frame counters every S seconds, 0 never (default: 10)")
    signing = parser.add_argument_group(
        "MAVLink 2 signing", "A key file holds the 32-byte secret as 64 hex digits (`openssl rand -hex 32`; from a "
        "MAVProxy passphrase: `printf %s PASSPHRASE | sha256sum | cut -c1-64`) or as 32 raw bytes, and must be "
        "readable by its owner only (chmod 600).")
    signing.add_argument("--pilot-key", metavar="FILE", default=None,
                         help="check the pilots' signed frames with this key: badly signed or replayed ones are "
                         "dropped and counted (/health, /metrics)")
    signing.add_argument("--require-signing", action="store_true",
                         help="drop unsigned pilot frames too (needs --pilot-key)")
    signing.add_argument("--vehicle-key", metavar="FILE", default=None,
                         help="sign what the co-pilot changes or adds for the vehicle with this key (default: "
                         "--pilot-key; with neither, signed frames it would change go out unchanged); a key "
                         "other than --pilot-key re-signs every signed pilot frame for the vehicle")
    signing.add_argument("--signing-state", metavar="FILE", default=None,
                         help="keep the pilot streams' last signing timestamps in this file, so a restart does not "
                         "accept a replayed frame (default: beside --pilot-key, as KEY.streams)")
    copilot = parser.add_argument_group("co-pilot")
    copilot.add_argument("--mode", type=_mode, default="md-sc",
                         help="nsc (no shared control), sd-sc, md-sc, md-sc-ref (reference-aware D), "
                         "md-sc-plan (z from the session's task plan) or fixed:ALPHA (default: md-sc)")
    copilot.add_argument("--bundle", metavar="PATH", default=None,
                         help="model bundle folder (default: the one shipped in the package)")
    copilot.add_argument("--authority", choices=("paper", "smooth"), default="paper",
                         help="score -> alpha: the paper's step map, or with hysteresis, dwell and slew (default: paper)")
    copilot.add_argument("--confidence", choices=("gate", "weight", "argmax"), default="gate",
                         help="how classifier uncertainty enters the scores (default: gate)")
    copilot.add_argument("--task", choices=TASKS, default=default_task,
                         help="arm a session on this task at start-up (default: "
                         + (f"{default_task})" if default_task else "none; POST /session arms one)"))
    copilot.add_argument("--trainee", default="", help="the trainee's name for that session")
    copilot.add_argument("--api", default="127.0.0.1:8000", metavar="HOST:PORT",
                         help="REST API listener (default: 127.0.0.1:8000; port 0 picks one)")
    copilot.add_argument("--api-token", default=os.environ.get("COPILOT_API_TOKEN") or None, metavar="TOKEN",
                         help="Bearer token the API requires, >= 16 characters; needed for a non-loopback --api "
                         "(default: $COPILOT_API_TOKEN, which, unlike an argument, other users cannot read in ps)")
    copilot.add_argument("--record", metavar="DIR", default=None,
                         help="write one row per decision to DIR/decisions-<time>.parquet")
    copilot.add_argument("--progress-db", metavar="URL", default=None,
                         help=f"store each finished session's summary here: a SQLAlchemy URL ({_DB_EXAMPLE}) or "
                         f"a SQLite file path, 'off' not at all (default: {_DEFAULT_DB})")


def _mode(text: str) -> str:
    from copilot.skills.decision import parse_mode

    try:
        return parse_mode(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _proxy_config(args):
    from pathlib import Path

    from copilot.mavlink.signing import load_key
    from copilot.proxy import DEFAULT_PILOTS, ProxyConfig
    from copilot.signing_state import default_path

    if args.require_signing and not args.pilot_key:
        raise ValueError("--require-signing needs --pilot-key FILE")
    if args.signing_state and not args.pilot_key:
        raise ValueError("--signing-state keeps what --pilot-key checks: it needs --pilot-key FILE")
    config = ProxyConfig(pilots=args.pilot or list(DEFAULT_PILOTS), tlog=args.tlog,
                         stats_every_s=args.stats_every, require_signing=args.require_signing,
                         pilot_key=load_key(args.pilot_key) if args.pilot_key else None,
                         vehicle_key=load_key(args.vehicle_key) if args.vehicle_key else None,
                         signing_state=Path(args.signing_state or default_path(args.pilot_key)) if args.pilot_key else None)
    if getattr(args, "vehicle", None):
        config.vehicle = args.vehicle
    if args.max_thrust:
        config.max_thrust = args.max_thrust
    return config


def _copilot_options(args):
    from pathlib import Path

    from copilot.service import CopilotOptions

    return CopilotOptions(
        mode=args.mode, bundle=Path(args.bundle) if args.bundle else None, authority=args.authority,
        confidence=args.confidence, task=args.task, trainee=args.trainee, api=args.api, api_token=args.api_token,
        record=Path(args.record) if args.record else None, progress_db=_progress_db(args.progress_db))


_DB_EXAMPLE = "postgresql://user:password@host/school"
_DEFAULT_DB = "$COPILOT_PROGRESS_DB, else $XDG_DATA_HOME or ~/.local/share, /skill-copilot/progress.db"


def _progress_db(text: str | None) -> str | None:
    """The progress store's URL: ``text``, the default file where None, nothing where 'off'."""
    if text == "off":
        return None
    from copilot.progress.store import default_url

    return text or default_url()


@command
def _cmd_progress(sub) -> None:
    parser = sub.add_parser(
        "progress", help="a trainee's sessions: per-sub-skill score, time, assistance and tracking error; curves",
        description="Print the stored sessions of TRAINEE (a name, or an id of GET /trainees) in the order "
        "flown: per sub-skill the mean score and the seconds in it, the mean assistance and the position "
        "RMSE from the task's expert reference; --plot draws the curves across sessions (PNG).")
    parser.add_argument("trainee", metavar="TRAINEE", help="the trainee's name (as given to --trainee or "
                        "POST /session) or id")
    parser.add_argument("--db", metavar="URL", default=None,
                        help=f"the progress store: a SQLAlchemy URL or SQLite file path (default: {_DEFAULT_DB})")
    parser.add_argument("--plot", metavar="FILE", default=None, help="draw the curves to this PNG")
    parser.set_defaults(func=_progress)


def _progress(args) -> int:
    from copilot.progress.report import format_progress, plot_progress
    from copilot.progress.store import ProgressStore, default_url

    try:
        store = ProgressStore(args.db or default_url())
        try:
            trainee = store.find(args.trainee)
            if trainee is None:
                names = ", ".join(repr(t["name"]) for t in store.trainees()) or "none yet"
                return _fail("copilot progress", f"no trainee {args.trainee!r} in {store.shown} (trainees: {names})")
            progress = store.progress(trainee["id"])
        finally:
            store.close()
    except ValueError as error:  # ProgressStoreError: the database cannot be opened, or is too new
        return _fail("copilot progress", error)
    print(format_progress(progress))
    if args.plot:
        print(f"wrote {plot_progress(progress, args.plot)}")
    return 0


def _proxy(args, builtin_vehicle: bool = False) -> int:
    import asyncio

    from copilot.links import until_signalled
    from copilot.service import serve

    try:
        asyncio.run(until_signalled(serve(_proxy_config(args), _copilot_options(args), builtin_vehicle,
                                          speed=getattr(args, "speed", 1.0))))
    except (ValueError, OSError) as error:  # a bad bundle, API address or busy port: say so, no traceback
        return _fail(f"copilot {args.command}", error)
    return 0


def _demo(args) -> int:
    return _proxy(args, builtin_vehicle=True)


def _link(text: str) -> str:
    from copilot.links import parse_connection_string

    try:
        parse_connection_string(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="copilot",
        description="skill-copilot: a MAVLink co-pilot that trains drone pilots.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in COMMANDS:
        register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    try:
        return args.func(args) or 0
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
