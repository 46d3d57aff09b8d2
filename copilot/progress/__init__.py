"""Trainee progress: each finished session's summary, stored across sessions (SQLite or any SQLAlchemy URL).

summary.py   the per-decision accumulator of one session's summary (sans-IO)
tracker.py   where a session's run begins and ends, seen from the decisions (sans-IO)
schema.py    the tables; migrations/ their Alembic revisions, run on open
store.py     ProgressStore: open + migrate, add, trainees, progress
recorder.py  the service's adapter: tracker per tick, database calls on one worker thread
report.py    the per-sub-skill table and curves of `copilot progress`
"""
