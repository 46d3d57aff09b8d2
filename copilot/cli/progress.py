"""`copilot progress`: a trainee's stored sessions and their curves."""

from __future__ import annotations

from copilot.cli.shared import fail

DB_EXAMPLE = "postgresql://user:password@host/school"
DEFAULT_DB = "$COPILOT_PROGRESS_DB, else $XDG_DATA_HOME or ~/.local/share, /skill-copilot/progress.db"


def register(sub) -> None:
    parser = sub.add_parser(
        "progress", help="a trainee's sessions: per-sub-skill score, time, assistance and tracking error; curves",
        description="Print the stored sessions of TRAINEE (a name, or an id of GET /trainees) in the order "
        "flown: per sub-skill the mean score and the seconds in it, the mean assistance and the position "
        "RMSE from the task's expert reference; --plot draws the curves across sessions (PNG).")
    parser.add_argument("trainee", metavar="TRAINEE", help="the trainee's name (as given to --trainee or "
                        "POST /session) or id")
    parser.add_argument("--db", metavar="URL", default=None,
                        help=f"the progress store: a SQLAlchemy URL or SQLite file path (default: {DEFAULT_DB})")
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
                return fail("copilot progress", f"no trainee {args.trainee!r} in {store.shown} (trainees: {names})")
            progress = store.progress(trainee["id"])
        finally:
            store.close()
    except ValueError as error:  # ProgressStoreError: the database cannot be opened, or is too new
        return fail("copilot progress", error)
    print(format_progress(progress))
    if args.plot:
        print(f"wrote {plot_progress(progress, args.plot)}")
    return 0
