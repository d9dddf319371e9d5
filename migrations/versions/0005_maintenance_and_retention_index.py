"""maintenance (when the retention delete last ran) and an index on jobs (status, finished_at) for it

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-23
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    maintenance = op.create_table(
        "maintenance",
        sa.Column("task", sa.String(length=32), nullable=False),
        sa.Column("last_run_at", sa.DateTime(timezone=True), nullable=True),
        sa.PrimaryKeyConstraint("task", name=op.f("pk_maintenance")),
    )
    op.bulk_insert(maintenance, [{"task": "retention", "last_run_at": None}])
    op.create_index("ix_jobs_status_finished_at", "jobs", ["status", "finished_at"], unique=False)


def downgrade() -> None:
    op.drop_index("ix_jobs_status_finished_at", table_name="jobs")
    op.drop_table("maintenance")
