"""jobs.formulation is renamed jobs.method (the word for "which method" everywhere)

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-20
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # ALTER TABLE ... RENAME COLUMN on both SQLite (3.25+) and PostgreSQL: rows, indexes and the CHECK stay.
    op.alter_column("jobs", "formulation", new_column_name="method",
                    existing_type=sa.String(length=64), existing_nullable=False)


def downgrade() -> None:
    op.alter_column("jobs", "method", new_column_name="formulation",
                    existing_type=sa.String(length=64), existing_nullable=False)
