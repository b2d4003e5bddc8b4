"""Columns as long as what is written into them, and the CSV import's staging table.

``measurement.source`` was VARCHAR(32) but an import writes ``csv:`` and 64 hex digits;
``measurement.instrument``, ``design.target``, ``evaluation.target`` and
``stored_file.original_name`` hold names the user chooses. They become TEXT. SQLite
enforces no lengths (VARCHAR(n) and TEXT have the same affinity), so only PostgreSQL's
columns change; the migration environment compares them as equal on SQLite.

``import_row`` holds a measurements file's validated rows until the whole file is
moved into ``measurement`` in one transaction (``pmt_lab.db.csv_import``).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

#: (table, column, old length) of the columns that become TEXT.
WIDENED = (
    ("measurement", "source", 32),
    ("measurement", "instrument", 64),
    ("design", "target", 128),
    ("evaluation", "target", 128),
    ("stored_file", "original_name", 255),
)


def upgrade() -> None:
    if op.get_bind().dialect.name != "sqlite":
        for table, column, length in WIDENED:
            op.alter_column(table, column, type_=sa.Text(), existing_type=sa.String(length=length))
    op.create_table(
        "import_row",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("import_key", sa.String(length=32), nullable=False),
        sa.Column("row", sa.Integer(), nullable=False),
        sa.Column("sample", sa.String(length=64), nullable=False),
        sa.Column("step", sa.Integer(), nullable=False),
        sa.Column("region", sa.String(length=8), nullable=False),
        sa.Column("quantity", sa.String(length=32), nullable=False),
        sa.Column("value", sa.Float(), nullable=False),
        sa.Column("unit", sa.String(length=16), nullable=False),
        sa.Column("operator", sa.String(length=64), nullable=True),
        sa.Column("time", sa.DateTime(timezone=True), nullable=True),
        sa.Column("instrument", sa.Text(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_import_row")),
    )
    op.create_index(
        "ix_import_row_import_key_sample", "import_row", ["import_key", "sample"], unique=False
    )


def downgrade() -> None:
    op.drop_index("ix_import_row_import_key_sample", table_name="import_row")
    op.drop_table("import_row")
    if op.get_bind().dialect.name != "sqlite":
        # values longer than the old lengths would not fit: refuse rather than cut them
        for table, column, length in WIDENED:
            op.alter_column(table, column, type_=sa.String(length=length), existing_type=sa.Text())
