"""`copilot train`: the HSMM sub-skill labels, the classifier, the discriminators, the bundle."""

from __future__ import annotations

from copilot.cli.shared import DATASETS, count, fail


def register(sub) -> None:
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
                      "(default: %(default)s, i.e. 1 s; 1: none)")
    hsmm.add_argument("--stride", type=int, default=10,
                      help="frames pooled (block mean) into one HSMM observation (default: %(default)s, i.e. 5 Hz)")
    hsmm.add_argument("--seed", type=int, default=0, help="seed of the first Gibbs chain (default: %(default)s)")
    hsmm.add_argument("--chains", type=int, default=3,
                      help="independent Gibbs chains (seeds SEED, SEED+1, ...); the one with the highest final "
                      "log-likelihood is kept (default: %(default)s)")
    hsmm.add_argument("--max-states", type=int, default=20, help="weak-limit number of states (default: %(default)s)")
    hsmm.add_argument("--trunc", type=int, default=50,
                      help="longest segment, in observations (default: %(default)s, i.e. 10 s at stride 10)")
    hsmm.add_argument("--dur-prior", nargs=2, type=float, default=[30.0, 1.0], metavar=("ALPHA0", "BETA0"),
                      help="Gamma(shape, rate) prior of the Poisson duration rates, in observations (default: 30 1)")
    hsmm.add_argument("--select", nargs="*", default=None, metavar="ALPHA0,BETA0",
                      help="constrained model selection of the duration prior: fit each candidate and keep "
                      "the most accurate on the expert runs among those naming all five sub-skills; "
                      "without values, the grid 5,1 15,1 30,1 1,0.06")
    hsmm.add_argument("--max-sweeps", type=int, default=300, help="Gibbs sweeps at most (default: %(default)s)")
    hsmm.add_argument("--min-sweeps", type=int, default=30, help="Gibbs sweeps at least (default: %(default)s)")
    hsmm.add_argument("--tol", type=float, default=2e-3,
                      help="convergence: change of the mean log-likelihood between the last two windows of "
                      "10 sweeps, nats per observation (default: %(default)g)")
    hsmm.add_argument("--trace-every", type=int, default=10,
                      help="print the convergence trace every N sweeps (default: %(default)s; 0: never)")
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
    parser.add_argument("--out", default="runs/skills", help="run folder (default: %(default)s)")
    parser.add_argument("--bundle", default=None,
                        help="where `all` writes the bundle (default: <out>/bundle; the shipped one is "
                        "copilot/skills/default_bundle)")
    parser.add_argument("--seed", type=int, default=0, help="seed of weights and sampling (default: %(default)s)")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="torch device (default: %(default)s)")
    parser.add_argument("--threads", type=count, default=1,
                        help="torch CPU threads (default: %(default)s; 2 threads collapse when other jobs share the cores)")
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
        return fail(f"copilot train {args.part}", error)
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
        return fail("copilot train hsmm", error)
    return 0
