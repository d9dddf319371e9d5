"""SQLAlchemy tables and the job statuses.

The jobs table is the queue; the schema is created only by the Alembic migrations.
"""

from __future__ import annotations

import enum
from datetime import datetime, timezone

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    Index,
    Integer,
    MetaData,
    String,
    Text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, deferred, mapped_column

from .jsontype import CompressedJSON

NAMING = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)


class JobStatus(enum.StrEnum):
    """Where a job is in its life (the one list of statuses: the API, the table's CHECK and the queue use it).

    Only the queue module moves a job, each move a compare-and-set.
    """

    #: Accepted and waiting for a worker (also after a lost worker's lease expired).
    queued = "queued"
    #: Claimed by a worker that holds a lease on it and renews it by heartbeat.
    running = "running"
    #: The solver converged; the result is stored.
    succeeded = "succeeded"
    #: Did not converge, hit its time limit, raised, or its workers kept dying; ``error`` says which.
    failed = "failed"
    #: Cancelled by request (a running job keeps its last iterate as the result).
    cancelled = "cancelled"


UNFINISHED = (JobStatus.queued, JobStatus.running)
FINISHED = tuple(s for s in JobStatus if s not in UNFINISHED)


def one_of(column: str, values: type[enum.StrEnum]) -> str:
    """SQL ``column IN ('a', 'b', ...)`` over an enum's values (for a CHECK constraint)."""
    quoted = ", ".join(f"'{v.value}'" for v in values)
    return f"{column} IN ({quoted})"


class Job(Base):
    """One solve request and everything that happened to it."""

    __tablename__ = "jobs"
    __table_args__ = (
        CheckConstraint(one_of("status", JobStatus), name="status"),
        Index("ix_jobs_status_created_at", "status", "created_at"),
        Index("ix_jobs_created_at", "created_at"),
        Index("ix_jobs_owner_created_at", "owner", "created_at"),
        Index("ix_jobs_status_finished_at", "status", "finished_at"),  # the retention delete
        Index("ix_jobs_status_priority_turn", "status", "priority", "turn"),  # the fair claim
        Index("ix_jobs_batch_id", "batch_id"),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    #: what the job does: "solve" (its problem is one problem) or "calibration" (its problem is a calibration
    #: request: several trials of one subject)
    kind: Mapped[str] = mapped_column(String(16), nullable=False, default="solve", server_default="solve")
    status: Mapped[str] = mapped_column(String(16), nullable=False)
    method: Mapped[str] = mapped_column(String(64), nullable=False)
    options: Mapped[dict] = mapped_column(JSON, nullable=False)
    #: name, frames, dofs, muscles of the problem (for listings without loading the problem)
    summary: Mapped[dict] = mapped_column(JSON, nullable=False)
    problem: Mapped[dict] = deferred(mapped_column(CompressedJSON, nullable=False))
    result: Mapped[dict | None] = deferred(mapped_column(CompressedJSON, nullable=True))
    #: an import job's uploaded OpenSim files and import settings; its problem is ``{}`` until a worker imports it
    uploads: Mapped[dict | None] = deferred(mapped_column(CompressedJSON, nullable=True))
    has_result: Mapped[bool] = mapped_column(Boolean, nullable=False, default=False)
    attempts: Mapped[int] = mapped_column(Integer, nullable=False, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, nullable=False, default=3)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, nullable=False, default=False)
    worker_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    lease_expires_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    progress: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), nullable=False)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: id of the API key that submitted the job (none when submitted while the service was open)
    owner: Mapped[str | None] = mapped_column(String(32), nullable=True)
    #: stored size of the problem and result (for the per-key storage quota)
    stored_bytes: Mapped[int] = mapped_column(BigInteger, nullable=False, default=0, server_default="0")
    #: higher is claimed first; jobs of one priority are claimed in ``turn`` order
    priority: Mapped[int] = mapped_column(Integer, nullable=False, default=0, server_default="0")
    #: the job's place in the fair order among the queued jobs of its priority: set at submission so that the
    #: owners (keys) with queued jobs take turns (see ``app.store.queue``)
    turn: Mapped[int] = mapped_column(BigInteger, nullable=False, default=0, server_default="0")
    #: the batch (``batches.id``) the job was submitted in; none for a single job
    batch_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    #: the job's name within its batch (the trial), else none
    name: Mapped[str | None] = mapped_column(String(200), nullable=True)


class Batch(Base):
    """Jobs submitted together (one trial each): their statuses give the batch's, their results one download."""

    __tablename__ = "batches"
    __table_args__ = (Index("ix_batches_owner_created_at", "owner", "created_at"),)

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    name: Mapped[str | None] = mapped_column(String(200), nullable=True)
    #: id of the API key that submitted the batch (none when the service was open)
    owner: Mapped[str | None] = mapped_column(String(32), nullable=True)
    priority: Mapped[int] = mapped_column(Integer, nullable=False, default=0)
    size: Mapped[int] = mapped_column(Integer, nullable=False)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), nullable=False)


class ApiKey(Base):
    """An API key: only the sha256 of its token is stored; revoked keys are kept (their jobs keep an owner)."""

    __tablename__ = "api_keys"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    name: Mapped[str] = mapped_column(String(128), nullable=False)
    token_sha256: Mapped[str] = mapped_column(String(64), nullable=False, unique=True)
    admin: Mapped[bool] = mapped_column(Boolean, nullable=False, default=False)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), nullable=False)
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class Worker(Base):
    """A worker process as last seen (for /health)."""

    __tablename__ = "workers"

    id: Mapped[str] = mapped_column(String(128), primary_key=True)
    hostname: Mapped[str] = mapped_column(String(255), nullable=False)
    pid: Mapped[int] = mapped_column(Integer, nullable=False)
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), nullable=False)
    heartbeat_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), nullable=False, index=True)
    current_job_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    stopped_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class Maintenance(Base):
    """When a periodic task last ran against this database (a worker claims a run by a guarded UPDATE of its row).

    The migration creates the one row, ``retention`` (the delete of jobs past ``MRS_RETENTION_DAYS``)."""

    __tablename__ = "maintenance"

    task: Mapped[str] = mapped_column(String(32), primary_key=True)
    last_run_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class Counter(Base):
    """A monotonic count kept in the database, so that every worker adds to it and any API process serves it
    (``GET /metrics``): ``labels`` is the canonical JSON of the Prometheus labels."""

    __tablename__ = "counters"

    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    labels: Mapped[str] = mapped_column(String(200), primary_key=True)
    value: Mapped[float] = mapped_column(Float, nullable=False)
