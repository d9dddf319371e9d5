"""The jobs table as a queue. Every status change is one guarded ``UPDATE ... RETURNING`` (compare-and-set).

Claiming takes the oldest queued job: on PostgreSQL the subquery locks it with ``FOR UPDATE SKIP LOCKED``
so concurrent claimers pass over each other; on SQLite (WAL mode, busy timeout) the single UPDATE
statement is atomic because SQLite runs one writer at a time. A claim increments ``attempts`` and
sets a lease; the worker renews the lease by heartbeat and finishes the job only while it still
holds it (same worker id and attempt, status ``running``). Expired leases are swept back to
``queued`` (or to ``failed`` once ``max_attempts`` claims were used up).
"""

from __future__ import annotations

import math
import uuid
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any, Iterable, Literal

from sqlalchemy import Engine, String, cast, delete, func, insert, literal, select, update

from . import jsontype as codec
from .models import FINISHED, Job, JobStatus, Worker, utcnow

QUEUED, RUNNING = JobStatus.queued.value, JobStatus.running.value
SUCCEEDED, FAILED, CANCELLED = JobStatus.succeeded.value, JobStatus.failed.value, JobStatus.cancelled.value
FINISHED_VALUES = tuple(s.value for s in FINISHED)

#: Columns of a job without its problem and result blobs.
JOB_COLUMNS = tuple(c for c in Job.__table__.c if c.name not in ("problem", "result"))


@dataclass(frozen=True)
class Claim:
    """A job as handed to a worker: the lease is valid for this (worker_id, attempt) pair only."""

    id: str
    attempt: int
    formulation: str
    options: dict[str, Any]
    problem: dict[str, Any]
    cancel_requested: bool


def new_job_id() -> str:
    return uuid.uuid4().hex


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    return value


class Queue:
    """Queue operations on one engine. Each method runs in its own short transaction."""

    def __init__(self, engine: Engine, compress_min_bytes: int = codec.DEFAULT_MIN_COMPRESS) -> None:
        self.engine = engine
        self.compress_min_bytes = compress_min_bytes
        self.postgres = engine.dialect.name == "postgresql"

    # --- producers and readers -------------------------------------------------------------------

    def enqueue(self, problem: dict[str, Any], formulation: str, options: dict[str, Any], summary: dict[str, Any],
                max_attempts: int = 3, job_id: str | None = None) -> dict[str, Any]:
        """Store a validated job as ``queued``; returns its row (without blobs)."""
        values = dict(
            id=job_id or new_job_id(), status=QUEUED, formulation=formulation, options=options, summary=summary,
            problem=codec.encode(problem, self.compress_min_bytes), result=None, has_result=False, attempts=0,
            max_attempts=max_attempts, cancel_requested=False, created_at=utcnow(),
        )
        with self.engine.begin() as conn:
            row = conn.execute(insert(Job).values(**values).returning(*JOB_COLUMNS)).mappings().one()
        return dict(row)

    def get(self, job_id: str) -> dict[str, Any] | None:
        with self.engine.connect() as conn:
            row = conn.execute(select(*JOB_COLUMNS).where(Job.id == job_id)).mappings().first()
        return dict(row) if row else None

    def list(self, statuses: Iterable[str] = (), limit: int = 50, offset: int = 0) -> tuple[list[dict[str, Any]], int]:
        """Jobs newest first (optionally of the given statuses) and the total count."""
        statuses = list(statuses)
        query = select(*JOB_COLUMNS)
        count = select(func.count()).select_from(Job)
        if statuses:
            query = query.where(Job.status.in_(statuses))
            count = count.where(Job.status.in_(statuses))
        query = query.order_by(Job.created_at.desc(), Job.id.desc()).limit(limit).offset(offset)
        with self.engine.connect() as conn:
            rows = [dict(r) for r in conn.execute(query).mappings()]
            total = conn.execute(count).scalar_one()
        return rows, int(total)

    def result_json(self, job_id: str) -> tuple[dict[str, Any] | None, bytes | None]:
        """The job row and its result's JSON text (None when there is no result)."""
        with self.engine.connect() as conn:
            row = conn.execute(select(*JOB_COLUMNS, Job.result).where(Job.id == job_id)).mappings().first()
        if row is None:
            return None, None
        data = dict(row)
        blob = data.pop("result")
        return data, (codec.decode_bytes(blob) if blob is not None else None)

    def problem(self, job_id: str) -> dict[str, Any] | None:
        with self.engine.connect() as conn:
            blob = conn.execute(select(Job.problem).where(Job.id == job_id)).scalar_one_or_none()
        return codec.decode(blob)

    def counts(self) -> dict[str, int]:
        with self.engine.connect() as conn:
            rows = conn.execute(select(Job.status, func.count()).group_by(Job.status)).all()
        out = {s.value: 0 for s in JobStatus}
        out.update({status: int(n) for status, n in rows})
        return out

    # --- user actions --------------------------------------------------------------------------------

    def cancel(self, job_id: str) -> tuple[Literal["cancelled", "requested", "finished", "missing"], dict | None]:
        """Cancel a queued job at once; ask a running one to stop (its worker checks while solving)."""
        now = utcnow()
        with self.engine.begin() as conn:
            row = conn.execute(
                update(Job).where(Job.id == job_id, Job.status == QUEUED)
                .values(status=CANCELLED, cancel_requested=True, finished_at=now, error="cancelled before it started")
                .returning(*JOB_COLUMNS)).mappings().first()
        if row:
            return "cancelled", dict(row)
        with self.engine.begin() as conn:
            row = conn.execute(
                update(Job).where(Job.id == job_id, Job.status == RUNNING).values(cancel_requested=True)
                .returning(*JOB_COLUMNS)).mappings().first()
        if row:
            return "requested", dict(row)
        row = self.get(job_id)
        return ("finished", row) if row else ("missing", None)

    def delete(self, job_id: str) -> Literal["deleted", "unfinished", "missing"]:
        """Remove a finished job and its result; queued or running jobs are kept (cancel them first)."""
        with self.engine.begin() as conn:
            gone = conn.execute(delete(Job).where(Job.id == job_id, Job.status.in_(FINISHED_VALUES))
                                .returning(Job.id)).first()
        if gone:
            return "deleted"
        return "unfinished" if self.get(job_id) else "missing"

    # --- workers ------------------------------------------------------------------------------------------

    def has_queued(self) -> bool:
        """A cheap read (no write lock) so idle workers can poll often without contending."""
        with self.engine.connect() as conn:
            return conn.execute(select(Job.id).where(Job.status == QUEUED).limit(1)).first() is not None

    def claim_next(self, worker_id: str, lease_seconds: float) -> Claim | None:
        """Atomically take the oldest queued job, or None when the queue is empty."""
        now = utcnow()
        oldest = (select(Job.id).where(Job.status == QUEUED)
                  .order_by(Job.created_at, Job.id).limit(1))
        if self.postgres:
            oldest = oldest.with_for_update(skip_locked=True)
        stmt = (update(Job).where(Job.id == oldest.scalar_subquery(), Job.status == QUEUED)
                .values(status=RUNNING, attempts=Job.attempts + 1, worker_id=worker_id, started_at=now,
                        heartbeat_at=now, lease_expires_at=now + timedelta(seconds=lease_seconds), progress=None)
                .returning(Job.id, Job.attempts, Job.formulation, Job.options, Job.problem, Job.cancel_requested))
        with self.engine.begin() as conn:
            row = conn.execute(stmt).first()
        if row is None:
            return None
        return Claim(id=row.id, attempt=row.attempts, formulation=row.formulation, options=dict(row.options or {}),
                     problem=codec.decode(row.problem), cancel_requested=bool(row.cancel_requested))

    def _held(self, claim_id: str, worker_id: str, attempt: int):  # noqa: ANN202 - SQL expression list
        return (Job.id == claim_id, Job.worker_id == worker_id, Job.attempts == attempt, Job.status == RUNNING)

    def touch(self, claim: Claim, worker_id: str, lease_seconds: float,
              progress: dict[str, Any] | None = None) -> bool | None:
        """Renew the lease (and store progress); returns cancel_requested, or None if the lease was lost."""
        now = utcnow()
        values: dict[str, Any] = dict(heartbeat_at=now, lease_expires_at=now + timedelta(seconds=lease_seconds))
        if progress is not None:
            values["progress"] = _finite(progress)
        with self.engine.begin() as conn:
            row = conn.execute(update(Job).where(*self._held(claim.id, worker_id, claim.attempt)).values(**values)
                               .returning(Job.cancel_requested)).first()
        return None if row is None else bool(row.cancel_requested)

    def finish(self, claim: Claim, worker_id: str, status: str, result: dict[str, Any] | None, error: str | None,
               progress: dict[str, Any] | None = None) -> bool:
        """Record the outcome if this worker still holds the job; False means someone else owns it now."""
        assert status in FINISHED_VALUES
        values: dict[str, Any] = dict(status=status, error=error, finished_at=utcnow(), lease_expires_at=None,
                                      has_result=result is not None,
                                      result=None if result is None else codec.encode(result, self.compress_min_bytes))
        if progress is not None:
            values["progress"] = _finite(progress)
        with self.engine.begin() as conn:
            row = conn.execute(update(Job).where(*self._held(claim.id, worker_id, claim.attempt)).values(**values)
                               .returning(Job.id)).first()
        return row is not None

    def release(self, claim: Claim, worker_id: str) -> bool:
        """Hand a job back to the queue (worker shutting down); the attempt does not count."""
        with self.engine.begin() as conn:
            row = conn.execute(update(Job).where(*self._held(claim.id, worker_id, claim.attempt))
                               .values(status=QUEUED, attempts=Job.attempts - 1, worker_id=None, started_at=None,
                                       lease_expires_at=None, heartbeat_at=None, progress=None)
                               .returning(Job.id)).first()
        return row is not None

    def requeue_expired(self, now: datetime | None = None) -> dict[str, list[str]]:
        """Sweep jobs whose lease expired: cancelled if asked, failed when out of attempts, else re-queued."""
        now = now or utcnow()
        expired = (Job.status == RUNNING, Job.lease_expires_at < now)
        out: dict[str, list[str]] = {}
        with self.engine.begin() as conn:
            out["cancelled"] = list(conn.execute(
                update(Job).where(*expired, Job.cancel_requested.is_(True))
                .values(status=CANCELLED, finished_at=now, lease_expires_at=None,
                        error="cancelled (its worker was lost while stopping)")
                .returning(Job.id)).scalars())
            out["failed"] = list(conn.execute(
                update(Job).where(*expired, Job.attempts >= Job.max_attempts)
                .values(status=FAILED, finished_at=now, lease_expires_at=None,
                        error=literal("worker lost (lease expired) on each of ") + cast(Job.attempts, String)
                        + literal(" attempts; giving up"))
                .returning(Job.id)).scalars())
            out["requeued"] = list(conn.execute(
                update(Job).where(*expired, Job.attempts < Job.max_attempts)
                .values(status=QUEUED, worker_id=None, lease_expires_at=None, progress=None,
                        error=literal("worker lost (lease expired) on attempt ") + cast(Job.attempts, String)
                        + literal("; re-queued"))
                .returning(Job.id)).scalars())
        return out

    # --- worker registry (for /health) ----------------------------------------------------------------------

    def worker_seen(self, worker_id: str, hostname: str, pid: int, current_job_id: str | None,
                    stopped: bool = False) -> None:
        now = utcnow()
        with self.engine.begin() as conn:
            done = conn.execute(update(Worker).where(Worker.id == worker_id)
                                .values(heartbeat_at=now, current_job_id=current_job_id,
                                        stopped_at=now if stopped else None).returning(Worker.id)).first()
            if done is None:
                conn.execute(delete(Worker).where(Worker.heartbeat_at < now - timedelta(days=1)))
                conn.execute(insert(Worker).values(id=worker_id, hostname=hostname, pid=pid, started_at=now,
                                                   heartbeat_at=now, current_job_id=current_job_id,
                                                   stopped_at=now if stopped else None))

    def recent_workers(self, within_seconds: float) -> list[dict[str, Any]]:
        since = utcnow() - timedelta(seconds=within_seconds)
        with self.engine.connect() as conn:
            rows = conn.execute(select(*Worker.__table__.c).where(Worker.heartbeat_at >= since, Worker.stopped_at.is_(None))
                                .order_by(Worker.id)).mappings().all()
        return [dict(r) for r in rows]
