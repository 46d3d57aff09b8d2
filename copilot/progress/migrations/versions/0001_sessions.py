"""Trainees, their sessions and each session's per-sub-skill summary.

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "trainees",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_trainees"),
        sa.UniqueConstraint("name", name="uq_trainees_name"),
    )
    op.create_table(
        "sessions",
        sa.Column("id", sa.Integer),
        sa.Column("trainee_id", sa.Integer, nullable=False),
        sa.Column("task", sa.String(16), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("duration_s", sa.Float, nullable=False),
        sa.Column("ticks", sa.Integer, nullable=False),
        sa.Column("task_fraction", sa.Float, nullable=False),
        sa.Column("mean_assistance", sa.Float, nullable=False),
        sa.Column("tracking_rmse_m", sa.Float),
        sa.Column("modes", sa.String(200), nullable=False),
        sa.Column("bundle", sa.String(64)),
        sa.Column("end_reason", sa.String(200), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_sessions"),
        sa.ForeignKeyConstraint(["trainee_id"], ["trainees.id"], name="fk_sessions_trainee_id_trainees",
                                ondelete="CASCADE"),
    )
    op.create_index("ix_sessions_trainee_id_started_at", "sessions", ["trainee_id", "started_at"])
    op.create_table(
        "session_subskills",
        sa.Column("session_id", sa.Integer, nullable=False),
        sa.Column("subskill", sa.String(32), nullable=False),
        sa.Column("seconds", sa.Float, nullable=False),
        sa.Column("mean_score", sa.Float),
        sa.Column("mean_assistance", sa.Float, nullable=False),
        sa.Column("tracking_rmse_m", sa.Float),
        sa.PrimaryKeyConstraint("session_id", "subskill", name="pk_session_subskills"),
        sa.ForeignKeyConstraint(["session_id"], ["sessions.id"], name="fk_session_subskills_session_id_sessions",
                                ondelete="CASCADE"),
    )


def downgrade() -> None:
    op.drop_table("session_subskills")
    op.drop_index("ix_sessions_trainee_id_started_at", "sessions")
    op.drop_table("sessions")
    op.drop_table("trainees")
