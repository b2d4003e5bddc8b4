"""Forward-model calibrations fitted to scanned coupons.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "model_calibration",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("batch_id", sa.Integer(), nullable=True),
        sa.Column("material", sa.JSON(), nullable=False),
        sa.Column("parameters", sa.JSON(), nullable=False),
        sa.Column("residuals", sa.JSON(), nullable=False),
        sa.Column("samples", sa.JSON(), nullable=False),
        sa.Column("operator", sa.String(length=64), nullable=False),
        sa.Column("station", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["batch_id"], ["batch.id"], name=op.f("fk_model_calibration_batch_id_batch")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_model_calibration")),
    )
    with op.batch_alter_table("model_calibration", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_model_calibration_batch_id"), ["batch_id"], unique=False
        )


def downgrade() -> None:
    with op.batch_alter_table("model_calibration", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_model_calibration_batch_id"))
    op.drop_table("model_calibration")
