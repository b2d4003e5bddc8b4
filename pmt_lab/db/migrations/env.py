"""Alembic environment: migrations run on a connection handed in by pmt_lab.db.migrate."""

from __future__ import annotations

from alembic import context

from pmt_lab.db.migrate import compare_type
from pmt_lab.db.models import Base

connection = context.config.attributes.get("connection")
if connection is None:
    raise RuntimeError("migrations run through `pmt-lab db upgrade`, not the alembic command")


context.configure(
    connection=connection,
    target_metadata=Base.metadata,
    render_as_batch=connection.dialect.name == "sqlite",
    compare_type=compare_type,
)
with context.begin_transaction():
    context.run_migrations()
