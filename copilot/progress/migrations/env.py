"""Alembic's environment for the progress store: run on the connection ``ProgressStore`` passes in.

There is no alembic.ini: ``copilot.progress.store.migrate`` configures Alembic in code and
hands over its open connection as ``config.attributes["connection"]``. ``render_as_batch``
lets later migrations alter SQLite tables (SQLite has no ALTER COLUMN; Alembic copies the table).
"""

from alembic import context

from copilot.progress.schema import metadata

context.configure(connection=context.config.attributes["connection"], target_metadata=metadata,
                  render_as_batch=True)
with context.begin_transaction():
    context.run_migrations()
