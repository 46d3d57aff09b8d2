"""`copilot eval`: the co-pilot on the progressive, uneven and confusable pilots."""

from __future__ import annotations

from copilot.cli.shared import TASKS, count, fail, profiles_option


def register(sub) -> None:
    parser = sub.add_parser(
        "eval", help="evaluate the co-pilot on the progressive, uneven and confusable pilots (paper Fig. 3, "
        "Table 2, Fig. 4; paired CIs, targeting)",
        description="Fly the evaluation pilots in closed loop through the shipped decision core under each "
        "variant (nsc, sd-sc, md-sc, ...), with the same pilots and seeds for every variant, and write "
        "<out>/report.md with the tables and figures, the PNGs and runs/ticks Parquet files.")
    parser.add_argument("scenario", choices=("progressive", "uneven", "confusable", "all"), nargs="?", default="all",
                        help="which scenario to run (default: %(default)s)")
    parser.add_argument("--over-mavlink", action="store_true",
                        help="instead: fly uneven-3 on task A through copilot demo and copilot pilot over UDP "
                        "in real time and compare it with the offline rollout (exit 1 if outside the tolerance)")
    parser.add_argument("--out", default="runs/eval", help="output folder (default: %(default)s)")
    parser.add_argument("--bundle", default=None, help="model bundle folder (default: the shipped one)")
    parser.add_argument("--modes", nargs="+", default=None, metavar="VARIANT",
                        help="variants the uneven scenario compares (default: all; nsc always flies)")
    parser.add_argument("--runs", type=count, default=None,
                        help="runs per profile per task (default: progressive 10, uneven 6, confusable 4, "
                        "expert reference 2)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, help="tasks (default: A B C)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pilots' noise (default: %(default)s)")
    parser.add_argument("--workers", type=count, default=None, help="processes (default: every core)")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run on a Ray cluster: auto, ray://HOST:PORT, or local (needs the [ray] extra)")
    parser.add_argument("--batch", type=int, default=None, metavar="JOBS",
                        help="runs of one task flown side by side, one model call per tick for all of them "
                        "(default: EvalConfig.batch; 0: each run's decision core alone; the results are the same)")
    parser.add_argument("--quick", action="store_true",
                        help="a tiny campaign for CI: 1 run, task A, levels 1/4/7/10, nsc/sd-sc/md-sc")
    parser.add_argument("--report-only", action="store_true",
                        help="rewrite <out>/report.md from the results already there, without flying")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    profiles_option(parser)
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
    if args.batch is not None:
        config = dataclasses.replace(config, batch=args.batch)
    try:
        report = report_again(config) if args.report_only else evaluate(config)
    except ValueError as error:
        return fail("copilot eval", error)
    print(f"wrote {report}")
    return 0
