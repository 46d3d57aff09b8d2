"""`copilot data`: generate the demonstration datasets; plot the tasks and the pilots."""

from __future__ import annotations

from copilot.cli.shared import DATASETS, TASKS, count, fail, profiles_option


def register(sub) -> None:
    parser = sub.add_parser("data", help="generate the demonstration datasets; plot the tasks")
    actions = parser.add_subparsers(dest="data_command", required=True, metavar="ACTION")
    generate = actions.add_parser(
        "generate",
        help="fly the synthetic pilots on tasks A-C and write expert/novice/progressive/uneven Parquet files",
        description="Fly every pilot profile of each dataset on the tasks in closed loop (batched) and "
        "write <out>/<dataset>.parquet (schema: trainer/datasets.py). Prints tracking-error sanity tables.",
    )
    generate.add_argument("--out", default="data", help="output folder (default: data/)")
    generate.add_argument("--seed", type=int, default=0, help="seed of the pilots' noise (default: %(default)s)")
    generate.add_argument(
        "--datasets", nargs="+", default=None, metavar="NAME",
        help=f"which datasets to write: {', '.join(DATASETS)} or a group of --profiles (default: all of them)",
    )
    profiles_option(generate)
    generate.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS,
                          help="which tasks each pilot flies (default: A B C)")
    generate.add_argument("--runs", type=count, default=None,
                          help="runs per pilot per task for every dataset (default: the paper's, 10; uneven 6)")
    generate.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    generate.set_defaults(func=_data_generate)
    plot = actions.add_parser("plot-tasks", help="draw tasks A-C in 3D, coloured by designed sub-skill (paper Fig. 2)")
    plot.add_argument("--out", default="data/tasks.png", help="image file to write (default: %(default)s)")
    plot.set_defaults(func=_data_plot_tasks)
    pilots = actions.add_parser(
        "plot-pilots", help="where each uneven pilot's weakness shows: command noise per sub-skill and channel, RMSE",
        description="Fly an expert-like baseline and each profile of a group (default: the uneven pilots) on "
        "tasks A-C, then draw per sub-skill the command noise in each channel relative to the baseline's and "
        "the tracking error, weak sub-skills marked.")
    pilots.add_argument("--out", default="data/pilots.png", help="image file to write (default: %(default)s)")
    pilots.add_argument("--group", default="uneven", help="profile group to draw (default: %(default)s)")
    pilots.add_argument("--baseline", default="progressive-10", help="expert-like reference (default: %(default)s)")
    pilots.add_argument("--repeats", type=count, default=3, help="runs per profile per task (default: %(default)s)")
    profiles_option(pilots)
    pilots.set_defaults(func=_data_plot_pilots)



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
        return fail("copilot data generate", error)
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
        return fail("copilot data plot-pilots", f"no profile group {args.group!r} (groups: {', '.join(sets)})")
    try:
        baseline = get_profile(args.baseline, extra)
    except ValueError as error:
        return fail("copilot data plot-pilots", error)
    signature = measure((baseline, *sets[args.group]), repeats=args.repeats)
    print(f"wrote {plot_pilots(args.out, signature, baseline.name)}")
    return 0


def _data_plot_tasks(args) -> int:
    from trainer.plots import plot_tasks

    print(f"wrote {plot_tasks(args.out)}")
    return 0
