"""The progress store's tables (SQLAlchemy Core), as the newest migration leaves them.

The migrations (``migrations/versions/``) create and change the schema; these tables are what
the queries are written against, and a test checks the two agree (Alembic's
``compare_metadata`` after upgrading an empty database), so a table changed here without a
migration fails the suite.

    trainees           id, name (unique; "" is the unnamed trainee), created_at
    sessions           id, trainee_id, task, started_at (UTC), duration_s, ticks, task_fraction, mean_assistance,
                       tracking_rmse_m, modes ("md-sc" or "md-sc,nsc" after a switch), bundle, end_reason,
                       inputs (what the trainee flew with, "input/vehicle mode": "sticks/stabilized",
                       "attitude/offboard"; "" for sessions stored before it was kept)
    session_subskills  (session_id, subskill), seconds, mean_score, mean_assistance, tracking_rmse_m
"""

from __future__ import annotations

from sqlalchemy import Column, DateTime, Float, ForeignKey, Index, Integer, MetaData, String, Table

__all__ = ["metadata", "session_subskills", "sessions", "trainees"]

metadata = MetaData(naming_convention={
    "ix": "ix_%(table_name)s_%(column_0_name)s", "uq": "uq_%(table_name)s_%(column_0_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s", "pk": "pk_%(table_name)s"})

trainees = Table(
    "trainees", metadata,
    Column("id", Integer, primary_key=True),
    Column("name", String(200), nullable=False, unique=True),
    Column("created_at", DateTime(timezone=True), nullable=False),
)

sessions = Table(
    "sessions", metadata,
    Column("id", Integer, primary_key=True),
    Column("trainee_id", Integer, ForeignKey("trainees.id", ondelete="CASCADE"), nullable=False),
    Column("task", String(16), nullable=False),
    Column("started_at", DateTime(timezone=True), nullable=False),
    Column("duration_s", Float, nullable=False),  # flight time: ticks x 20 ms
    Column("ticks", Integer, nullable=False),
    Column("task_fraction", Float, nullable=False),  # how far into the task: (last k + 1) / T
    Column("mean_assistance", Float, nullable=False),  # mean of 1 - alpha
    Column("tracking_rmse_m", Float),  # position RMSE from the expert reference, m
    Column("modes", String(200), nullable=False),
    Column("bundle", String(64)),  # the scoring bundle's id (GET /health)
    Column("end_reason", String(200), nullable=False),
    Column("inputs", String(200), nullable=False, server_default=""),
    Index("ix_sessions_trainee_id_started_at", "trainee_id", "started_at"),
)

session_subskills = Table(
    "session_subskills", metadata,
    Column("session_id", Integer, ForeignKey("sessions.id", ondelete="CASCADE"), primary_key=True),
    Column("subskill", String(32), primary_key=True),
    Column("seconds", Float, nullable=False),
    Column("mean_score", Float),
    Column("mean_assistance", Float, nullable=False),
    Column("tracking_rmse_m", Float),
)
