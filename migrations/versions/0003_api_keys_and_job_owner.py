"""api_keys (hashed tokens) and the owner and stored size of each job

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-21
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "api_keys",
        sa.Column("id", sa.String(length=32), nullable=False),
        sa.Column("name", sa.String(length=128), nullable=False),
        sa.Column("token_sha256", sa.String(length=64), nullable=False),
        sa.Column("admin", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("revoked_at", sa.DateTime(timezone=True), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_api_keys")),
        sa.UniqueConstraint("token_sha256", name=op.f("uq_api_keys_token_sha256")),
    )
    # ADD COLUMN works on SQLite and PostgreSQL alike; existing jobs have no owner (submitted while open).
    op.add_column("jobs", sa.Column("owner", sa.String(length=32), nullable=True))
    op.add_column("jobs", sa.Column("stored_bytes", sa.BigInteger(), nullable=False, server_default="0"))
    op.create_index("ix_jobs_owner_created_at", "jobs", ["owner", "created_at"], unique=False)


def downgrade() -> None:
    op.drop_index("ix_jobs_owner_created_at", table_name="jobs")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("stored_bytes")
        batch.drop_column("owner")
    op.drop_table("api_keys")
