"""The progress store: finished sessions' summaries in SQLite by default, or any SQLAlchemy database.

``ProgressStore(url)`` opens the database and brings its schema to the newest revision before
anything else (``migrate``), so a co-pilot or ``copilot progress`` pointed at an old file
upgrades it, at a new one creates it, and at a database a newer skill-copilot wrote refuses
with the reason. Every call is synchronous and short; the service makes them from one worker
thread (``recorder.py``), never on the proxy's loop.

Where: ``default_url()``, the file ``$XDG_DATA_HOME/skill-copilot/progress.db`` (else
``~/.local/share/...``), or ``$COPILOT_PROGRESS_DB``; ``--progress-db`` takes a path or a URL
such as ``postgresql://user:pass@host/school`` (psycopg 3 serves plain ``postgresql://``).

Migrations are Alembic's, shipped in ``migrations/`` and run in code (no alembic.ini). Alembic
rather than a home-made version table because it already does what one would rewrite: a
revision graph with a stamp table, transactional upgrades on Postgres, SQLite's
copy-and-move table changes (batch mode), and ``compare_metadata``, which the tests use to
check that the migrations build exactly ``schema.py``. A new revision is one file in
``migrations/versions/`` whose ``down_revision`` is the last one.
"""

from __future__ import annotations

import logging
import os
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path

import sqlalchemy as sa
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, IntegrityError, SQLAlchemyError

from copilot.progress.schema import session_subskills, sessions, trainees
from copilot.progress.summary import SessionSummary

__all__ = ["MIGRATIONS", "ProgressStore", "ProgressStoreError", "default_url", "migrate", "parse_url"]

log = logging.getLogger(__name__)
# Alembic logs at INFO as it imports (one "setup plugin" line per plugin) and as it migrates; our line
# says the revision. Its warnings still show. Set before alembic is first imported: ``migrate`` imports it.
logging.getLogger("alembic").setLevel(logging.WARNING)

MIGRATIONS = Path(__file__).parent / "migrations"


class ProgressStoreError(ValueError):
    """The store cannot be opened or used; the message names the database (password hidden) and why."""


def default_url() -> str:
    if os.environ.get("COPILOT_PROGRESS_DB"):
        return os.environ["COPILOT_PROGRESS_DB"]
    base = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return f"sqlite:///{base / 'skill-copilot' / 'progress.db'}"


def parse_url(text: str) -> URL:
    """A SQLAlchemy URL, or a file path (a SQLite file); ProgressStoreError if it is neither."""
    if "://" not in text:
        if not text.strip():
            raise ProgressStoreError("the progress database is a file path or a SQLAlchemy URL; got nothing")
        return URL.create("sqlite", database=str(Path(text).expanduser().resolve()))
    try:
        url = make_url(text)
    except (ArgumentError, ValueError) as error:
        raise ProgressStoreError(f"not a database URL: {text!r} ({error})") from None
    return url.set(drivername="postgresql+psycopg") if url.drivername == "postgresql" else url


def migrate(connection: sa.Connection, shown: str) -> str:
    """Upgrade the schema on ``connection`` (the store ``shown``) to the newest revision; that revision.
    Idempotent."""
    from alembic import command
    from alembic.config import Config
    from alembic.runtime.migration import MigrationContext
    from alembic.util import CommandError

    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.attributes["connection"] = connection
    try:
        command.upgrade(config, "head")
    except CommandError as error:  # a revision this code does not know
        raise ProgressStoreError(f"the progress store {shown} has a schema this skill-copilot does not "
                                 f"know ({error}); a newer version wrote it") from None
    return MigrationContext.configure(connection).get_current_revision()


def _transactional(engine: sa.Engine) -> None:
    """SQLite as SQLAlchemy documents it for real transactions: BEGIN where SQLAlchemy begins (so a
    failed write rolls back whole, savepoints and DDL included) and foreign keys enforced."""

    @sa.event.listens_for(engine, "connect")
    def connected(dbapi_connection, _record):
        dbapi_connection.isolation_level = None  # the driver begins nothing by itself
        dbapi_connection.execute("PRAGMA foreign_keys = ON")

    @sa.event.listens_for(engine, "begin")
    def begin(connection):
        connection.exec_driver_sql("BEGIN")


def _shown(url: URL) -> str:
    return url.render_as_string(hide_password=True)


def _utc(value: datetime) -> str:
    """ISO 8601 in UTC (SQLite gives naive datetimes back: they were written in UTC)."""
    value = value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
    return value.isoformat().replace("+00:00", "Z")


class ProgressStore:
    """Open (and migrate) the database at ``url``; ``add`` summaries, read ``trainees`` and ``progress``."""

    def __init__(self, url: str):
        self.url = parse_url(url)
        self.shown = _shown(self.url)
        try:
            if self.url.get_backend_name() == "sqlite" and self.url.database not in (None, "", ":memory:"):
                Path(self.url.database).parent.mkdir(parents=True, exist_ok=True)
            self.engine = sa.create_engine(self.url)
            if self.url.get_backend_name() == "sqlite":
                _transactional(self.engine)
            with self.engine.begin() as connection:
                self.revision = migrate(connection, self.shown)
        except (SQLAlchemyError, OSError, ImportError) as error:
            reason = getattr(error, "orig", None) or error  # the driver's words, without SQLAlchemy's link
            raise ProgressStoreError(f"cannot open the progress store {self.shown}: {reason}") from None
        log.info("progress store %s: schema revision %s", self.shown, self.revision)

    def close(self) -> None:
        self.engine.dispose()

    # -- writes -----------------------------------------------------------------------------------
    def add(self, summary: SessionSummary) -> int:
        """Store one session's summary (its trainee created on first sight); the session's id."""
        with self.engine.begin() as c:
            trainee_id = self._trainee_id(c, summary.trainee)
            session_id = c.execute(sessions.insert().values(
                trainee_id=trainee_id, task=summary.task, started_at=summary.started, duration_s=summary.duration_s,
                ticks=summary.ticks, task_fraction=summary.task_fraction, mean_assistance=summary.mean_assistance,
                tracking_rmse_m=summary.tracking_rmse_m,
                modes=",".join(summary.modes), bundle=summary.bundle, end_reason=summary.end_reason,
                inputs=",".join(summary.inputs),
            )).inserted_primary_key[0]
            if summary.subskills:
                c.execute(session_subskills.insert(), [
                    {"session_id": session_id, "subskill": name, "seconds": s.seconds, "mean_score": s.mean_score,
                     "mean_assistance": s.mean_assistance, "tracking_rmse_m": s.tracking_rmse_m}
                    for name, s in summary.subskills.items()])
        return session_id

    @staticmethod
    def _trainee_id(c: sa.Connection, name: str) -> int:
        query = sa.select(trainees.c.id).where(trainees.c.name == name)
        found = c.execute(query).scalar()
        if found is not None:
            return found
        try:
            with c.begin_nested():  # another co-pilot on the same server may add the name meanwhile
                return c.execute(trainees.insert().values(name=name, created_at=datetime.now(UTC))
                                 ).inserted_primary_key[0]
        except IntegrityError:
            return c.execute(query).scalar_one()

    # -- reads ------------------------------------------------------------------------------------
    def trainees(self) -> list[dict]:
        """Every trainee with their number of sessions and the first and last one's start, by name."""
        query = (sa.select(trainees.c.id, trainees.c.name, sa.func.count(sessions.c.id),
                           sa.func.min(sessions.c.started_at), sa.func.max(sessions.c.started_at))
                 .select_from(trainees.outerjoin(sessions)).group_by(trainees.c.id, trainees.c.name)
                 .order_by(trainees.c.name))
        with self.engine.connect() as c:
            rows = c.execute(query).all()
        return [{"id": id_, "name": name, "sessions": n, "first": first and _utc(first), "last": last and _utc(last)}
                for id_, name, n, first, last in rows]

    def find(self, trainee: str) -> dict | None:
        """The trainee named ``trainee``, else the one whose id it is; None if neither."""
        listed = self.trainees()
        by_name = [t for t in listed if t["name"] == trainee]
        by_id = [t for t in listed if trainee.isdigit() and t["id"] == int(trainee)]
        return (by_name or by_id or [None])[0]

    def progress(self, trainee_id: int) -> dict | None:
        """``{"trainee": ..., "sessions": [...]}`` in the order flown; None for an unknown id."""
        trainee = next((t for t in self.trainees() if t["id"] == trainee_id), None)
        if trainee is None:
            return None
        with self.engine.connect() as c:
            rows = c.execute(sa.select(sessions).where(sessions.c.trainee_id == trainee_id)
                             .order_by(sessions.c.started_at, sessions.c.id)).mappings().all()
            parts = c.execute(sa.select(session_subskills).join(sessions)
                              .where(sessions.c.trainee_id == trainee_id)).mappings().all()
        by_session = defaultdict(dict)
        for p in parts:
            by_session[p["session_id"]][p["subskill"]] = {
                "seconds": p["seconds"], "mean_score": p["mean_score"], "mean_assistance": p["mean_assistance"],
                "tracking_rmse_m": p["tracking_rmse_m"]}
        return {"trainee": trainee, "sessions": [
            {"id": r["id"], "task": r["task"], "started": _utc(r["started_at"]), "duration_s": r["duration_s"],
             "ticks": r["ticks"], "task_fraction": r["task_fraction"], "mean_assistance": r["mean_assistance"],
             "tracking_rmse_m": r["tracking_rmse_m"],
             "modes": r["modes"].split(","), "bundle": r["bundle"], "end_reason": r["end_reason"],
             "inputs": r["inputs"].split(",") if r["inputs"] else [],
             "subskills": by_session[r["id"]]}
            for r in rows]}
