"""batches, and the jobs' priority, fair-claim turn, batch and name

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-17
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "batches",
        sa.Column("id", sa.String(32), nullable=False),
        sa.Column("name", sa.String(200), nullable=True),
        sa.Column("owner", sa.String(32), nullable=True),
        sa.Column("priority", sa.Integer(), nullable=False),
        sa.Column("size", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_batches"),
    )
    op.create_index("ix_batches_owner_created_at", "batches", ["owner", "created_at"])
    op.add_column("jobs", sa.Column("priority", sa.Integer(), nullable=False, server_default="0"))
    op.add_column("jobs", sa.Column("turn", sa.BigInteger(), nullable=False, server_default="0"))
    op.add_column("jobs", sa.Column("batch_id", sa.String(32), nullable=True))
    op.add_column("jobs", sa.Column("name", sa.String(200), nullable=True))
    op.create_index("ix_jobs_status_priority_turn", "jobs", ["status", "priority", "turn"])
    op.create_index("ix_jobs_batch_id", "jobs", ["batch_id"])


def downgrade() -> None:
    op.drop_index("ix_jobs_batch_id", table_name="jobs")
    op.drop_index("ix_jobs_status_priority_turn", table_name="jobs")
    with op.batch_alter_table("jobs") as batch:
        for column in ("name", "batch_id", "turn", "priority"):
            batch.drop_column(column)
    op.drop_index("ix_batches_owner_created_at", table_name="batches")
    op.drop_table("batches")
