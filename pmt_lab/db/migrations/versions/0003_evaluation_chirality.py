"""Keep an evaluation's mirror-image check: ``evaluation.chirality`` (JSON, nullable).

The object is the ``evaluate`` JSON's ``chirality`` (``mirrored``,
``mirror_mean_deviation_mm`` and detail keys); evaluations stored before this revision
have none (NULL: not checked).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("evaluation") as batch:
        batch.add_column(sa.Column("chirality", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("evaluation") as batch:
        batch.drop_column("chirality")
