"""Alembic's environment: migrations run on the connection the store hands over (online mode
only; the server never writes SQL scripts)."""

from __future__ import annotations

from alembic import context

from service.records.tables import metadata

connection = context.config.attributes["connection"]
context.configure(connection=connection, target_metadata=metadata, render_as_batch=True)
with context.begin_transaction():
    context.run_migrations()
