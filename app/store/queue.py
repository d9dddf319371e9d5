"""The jobs table as a queue. Every status change is one guarded ``UPDATE ... RETURNING`` (compare-and-set).

Claiming takes the oldest queued job: on PostgreSQL the subquery locks it with ``FOR UPDATE SKIP LOCKED``
so concurrent claimers pass over each other; on SQLite (WAL mode, busy timeout) the single UPDATE
statement is atomic because SQLite runs one writer at a time. A claim increments ``attempts`` and
sets a lease; the worker renews the lease by heartbeat and finishes the job only while it still
holds it (same worker id and attempt, status ``running``). Expired leases are swept back to
``queued`` (or to ``failed`` once ``max_attempts`` claims were used up), and so is the job of a solve process
that crashed. Leases, heartbeats, the sweep and the retention cutoff use the database's clock, so a worker
whose clock is off can neither expire nor extend a lease wrongly. The retention delete runs at most once per
``every_seconds`` per database: the run is claimed by a guarded ``UPDATE`` of a row of ``maintenance``.
"""

from __future__ import annotations

import json
import math
import re
import uuid
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any, Iterable, Literal

from sqlalchemy import (
    ColumnElement,
    DateTime,
    Engine,
    String,
    and_,
    case,
    cast,
    delete,
    false,
    func,
    insert,
    literal,
    null,
    or_,
    select,
    type_coerce,
    update,
)

from . import counters
from .jsontype import DEFAULT_MIN_COMPRESS, CompressedJSON
from .models import FINISHED, UNFINISHED, Job, JobStatus, Maintenance, Worker, utcnow

#: Columns of a job without its problem and result blobs.
JOB_COLUMNS = tuple(c for c in Job.__table__.c if c.name not in ("problem", "result", "uploads"))


@dataclass(frozen=True)
class Claim:
    """A job as handed to a worker: the lease is valid for this (worker_id, attempt) pair only."""

    id: str
    attempt: int
    method: str
    options: dict[str, Any]
    problem: dict[str, Any]
    cancel_requested: bool
    #: an import job's files and settings (its ``problem`` is ``{}`` until imported), else None
    uploads: dict[str, Any] | None = None
    #: "solve", or "calibration" (the problem is then a calibration request)
    kind: str = "solve"


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    return value


_JOB_ID = re.compile(r"[0-9A-Za-z_-]{1,32}")


def _mine(job_id: str, scope: str | None) -> tuple:
    """WHERE terms for job ``job_id`` if ``scope`` (an owner id; None: anyone's) may see it (none if malformed)."""
    if not _JOB_ID.fullmatch(job_id):
        return (false(),)  # e.g. a NUL byte, which PostgreSQL refuses in text
    return (Job.id == job_id,) if scope is None else (Job.id == job_id, Job.owner == scope)


class Queue:
    """Queue operations on one engine. Each method runs in its own short transaction."""

    def __init__(self, engine: Engine, compress_min_bytes: int = DEFAULT_MIN_COMPRESS) -> None:
        self.engine = engine
        self._blob = CompressedJSON(compress_min_bytes)  # writes honour MRS_COMPRESS_MIN_BYTES
        self.postgres = engine.dialect.name == "postgresql"

    def db_now(self, plus_seconds: float = 0.0) -> ColumnElement[datetime]:
        """The database's clock plus ``plus_seconds``, as SQL (stored as the DateTime columns store a datetime)."""
        if self.postgres:
            return func.now() + timedelta(seconds=plus_seconds) if plus_seconds else func.now()
        # SQLite keeps a DateTime as text, 'YYYY-MM-DD HH:MM:SS.ffffff' in UTC, and compares it as text; its own
        # clock has millisecond precision
        return type_coerce(func.strftime("%Y-%m-%d %H:%M:%f000", "now", f"{plus_seconds:+.3f} seconds"),
                           DateTime(timezone=True))

    # --- producers and readers -------------------------------------------------------------------

    def enqueue(self, problem: dict[str, Any], method: str, options: dict[str, Any], summary: dict[str, Any],
                max_attempts: int = 3, uploads: dict[str, Any] | None = None, owner: str | None = None,
                stored_bytes: int = 0, kind: str = "solve") -> dict[str, Any]:
        """Store a validated job as ``queued`` for ``owner`` (an API key id); returns its row (without blobs)."""
        values = dict(
            id=uuid.uuid4().hex, kind=kind, status=JobStatus.queued, method=method, options=options, summary=summary,
            problem=literal(problem, self._blob), uploads=literal(uploads, self._blob), result=None,
            has_result=False, attempts=0, max_attempts=max_attempts, cancel_requested=False, created_at=utcnow(),
            owner=owner, stored_bytes=stored_bytes,
        )
        with self.engine.begin() as conn:
            row = conn.execute(insert(Job).values(**values).returning(*JOB_COLUMNS)).mappings().one()
        return dict(row)

    def get(self, job_id: str, scope: str | None = None) -> dict[str, Any] | None:
        """The job (None when missing or not ``scope``'s: an owner id, None for every job)."""
        with self.engine.connect() as conn:
            row = conn.execute(select(*JOB_COLUMNS).where(*_mine(job_id, scope))).mappings().first()
        return dict(row) if row else None

    def list(self, statuses: Iterable[JobStatus] = (), limit: int = 50, offset: int = 0,
             scope: str | None = None) -> tuple[list[dict[str, Any]], int]:
        """Jobs newest first (optionally of the given statuses, of ``scope``'s only) and the total count."""
        statuses = list(statuses)
        query = select(*JOB_COLUMNS)
        count = select(func.count()).select_from(Job)
        if scope is not None:
            query = query.where(Job.owner == scope)
            count = count.where(Job.owner == scope)
        if statuses:
            query = query.where(Job.status.in_(statuses))
            count = count.where(Job.status.in_(statuses))
        query = query.order_by(Job.created_at.desc(), Job.id.desc()).limit(limit).offset(offset)
        with self.engine.connect() as conn:
            rows = [dict(r) for r in conn.execute(query).mappings()]
            total = conn.execute(count).scalar_one()
        return rows, int(total)

    def result_json(self, job_id: str, scope: str | None = None) -> tuple[dict[str, Any] | None, bytes | None]:
        """The job row and its result's JSON text (None when there is no result)."""
        with self.engine.connect() as conn:
            result_text = type_coerce(Job.result, CompressedJSON(parse=False)).label("result")
            row = conn.execute(select(*JOB_COLUMNS, result_text).where(*_mine(job_id, scope))).mappings().first()
        if row is None:
            return None, None
        data = dict(row)
        return data, data.pop("result")

    def problem(self, job_id: str, scope: str | None = None) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
        """The job row and its problem (``{}`` for an import job a worker has not imported yet)."""
        with self.engine.connect() as conn:
            row = conn.execute(select(*JOB_COLUMNS, Job.problem).where(*_mine(job_id, scope))).mappings().first()
        if row is None:
            return None, None
        data = dict(row)
        return data, data.pop("problem")

    def usage(self, owner: str) -> tuple[int, int]:
        """``owner``'s queued plus running jobs and stored bytes (for the quotas)."""
        with self.engine.connect() as conn:
            active = conn.execute(select(func.count()).select_from(Job).where(
                Job.owner == owner, Job.status.in_(UNFINISHED))).scalar_one()
            stored = conn.execute(select(func.coalesce(func.sum(Job.stored_bytes), 0))
                                  .where(Job.owner == owner)).scalar_one()
        return int(active), int(stored)

    def delete_finished_before(self, cutoff: datetime | ColumnElement[datetime]) -> int:
        """Delete the jobs that finished before ``cutoff`` (retention); returns how many."""
        with self.engine.begin() as conn:
            gone = conn.execute(delete(Job).where(Job.status.in_(FINISHED), Job.finished_at < cutoff)
                                .returning(Job.id)).all()
        return len(gone)

    def retention(self, days: float, every_seconds: float = 60.0) -> int | None:
        """Delete the jobs finished more than ``days`` ago, unless a run began within ``every_seconds``.

        Returns how many were deleted, or None when this database's last run is too recent (any worker's)."""
        due = or_(Maintenance.last_run_at.is_(None), Maintenance.last_run_at < self.db_now(-every_seconds))
        with self.engine.begin() as conn:
            claimed = conn.execute(update(Maintenance).where(Maintenance.task == "retention", due)
                                   .values(last_run_at=self.db_now()).returning(Maintenance.task)).first()
        if claimed is None:
            return None
        return self.delete_finished_before(self.db_now(-days * 86400.0))

    def counts(self) -> dict[str, int]:
        with self.engine.connect() as conn:
            rows = conn.execute(select(Job.status, func.count()).group_by(Job.status)).all()
        out = {s.value: 0 for s in JobStatus}
        out.update({status: int(n) for status, n in rows})
        return out

    # --- user actions --------------------------------------------------------------------------------

    def cancel(self, job_id: str, scope: str | None = None
               ) -> tuple[Literal["cancelled", "requested", "finished", "missing"], dict | None]:
        """Cancel a queued job at once; ask a running one to stop (its worker checks while solving)."""
        now = self.db_now()
        with self.engine.begin() as conn:
            row = conn.execute(
                update(Job).where(*_mine(job_id, scope), Job.status == JobStatus.queued)
                .values(status=JobStatus.cancelled, cancel_requested=True, finished_at=now,
                        error="cancelled before it started")
                .returning(*JOB_COLUMNS)).mappings().first()
        if row:
            return "cancelled", dict(row)
        with self.engine.begin() as conn:
            row = conn.execute(
                update(Job).where(*_mine(job_id, scope), Job.status == JobStatus.running).values(cancel_requested=True)
                .returning(*JOB_COLUMNS)).mappings().first()
        if row:
            return "requested", dict(row)
        row = self.get(job_id, scope)
        return ("finished", row) if row else ("missing", None)

    def delete(self, job_id: str, scope: str | None = None) -> Literal["deleted", "unfinished", "missing"]:
        """Remove a finished job and its result; queued or running jobs are kept (cancel them first)."""
        with self.engine.begin() as conn:
            gone = conn.execute(delete(Job).where(*_mine(job_id, scope), Job.status.in_(FINISHED))
                                .returning(Job.id)).first()
        if gone:
            return "deleted"
        return "unfinished" if self.get(job_id, scope) else "missing"

    # --- workers ------------------------------------------------------------------------------------------

    def has_queued(self) -> bool:
        """A cheap read (no write lock) so idle workers can poll often without contending."""
        with self.engine.connect() as conn:
            return conn.execute(select(Job.id).where(Job.status == JobStatus.queued).limit(1)).first() is not None

    def claim_next(self, worker_id: str, lease_seconds: float) -> Claim | None:
        """Atomically take the oldest queued job, or None when the queue is empty."""
        now = self.db_now()
        oldest = (select(Job.id).where(Job.status == JobStatus.queued)
                  .order_by(Job.created_at, Job.id).limit(1))
        if self.postgres:
            oldest = oldest.with_for_update(skip_locked=True)
        stmt = (update(Job).where(Job.id == oldest.scalar_subquery(), Job.status == JobStatus.queued)
                .values(status=JobStatus.running, attempts=Job.attempts + 1, worker_id=worker_id, started_at=now,
                        heartbeat_at=now, lease_expires_at=self.db_now(lease_seconds), progress=None)
                .returning(Job.id, Job.attempts, Job.method, Job.options, Job.problem, Job.cancel_requested,
                           Job.uploads, Job.kind))
        with self.engine.begin() as conn:
            row = conn.execute(stmt).first()
            if row is not None:
                counters.add(conn, [(counters.CLAIMS, counters.labels_key())])
        if row is None:
            return None
        return Claim(id=row.id, attempt=row.attempts, method=row.method, options=dict(row.options or {}),
                     problem=row.problem, cancel_requested=bool(row.cancel_requested), uploads=row.uploads,
                     kind=row.kind)

    def _held(self, claim_id: str, worker_id: str, attempt: int):  # noqa: ANN202 - SQL expression list
        return (Job.id == claim_id, Job.worker_id == worker_id, Job.attempts == attempt,
                Job.status == JobStatus.running)

    def touch(self, claim: Claim, worker_id: str, lease_seconds: float,
              progress: dict[str, Any] | None = None) -> bool | None:
        """Renew the lease (and store progress); returns cancel_requested, or None if the lease was lost."""
        values: dict[str, Any] = dict(heartbeat_at=self.db_now(), lease_expires_at=self.db_now(lease_seconds))
        if progress is not None:
            values["progress"] = _finite(progress)
        with self.engine.begin() as conn:
            row = conn.execute(update(Job).where(*self._held(claim.id, worker_id, claim.attempt)).values(**values)
                               .returning(Job.cancel_requested)).first()
        return None if row is None else bool(row.cancel_requested)

    def set_problem(self, claim: Claim, worker_id: str, problem: dict[str, Any], summary: dict[str, Any]) -> bool:
        """Store an import job's imported problem and summary if this worker still holds the job."""
        with self.engine.begin() as conn:
            row = conn.execute(update(Job).where(*self._held(claim.id, worker_id, claim.attempt))
                               .values(problem=literal(problem, self._blob), summary=summary)
                               .returning(Job.id)).first()
        return row is not None

    def finish(self, claim: Claim, worker_id: str, status: JobStatus, result: dict[str, Any] | None, error: str | None,
               progress: dict[str, Any] | None = None) -> bool:
        """Record the outcome if this worker still holds the job; False means someone else owns it now."""
        assert status in FINISHED
        values: dict[str, Any] = dict(status=status, error=error, finished_at=self.db_now(), lease_expires_at=None,
                                      has_result=result is not None,
                                      stored_bytes=Job.stored_bytes + (len(json.dumps(result)) if result else 0),
                                      result=literal(result, self._blob))
        if progress is not None:
            values["progress"] = _finite(progress)
        with self.engine.begin() as conn:
            row = conn.execute(update(Job).where(*self._held(claim.id, worker_id, claim.attempt)).values(**values)
                               .returning(Job.id)).first()
            if row is not None:
                counters.add(conn, counters.solve_observations(claim.method, result))
        return row is not None

    def release(self, claim: Claim, worker_id: str) -> bool:
        """Hand a job back to the queue (worker shutting down); the attempt does not count."""
        with self.engine.begin() as conn:
            row = conn.execute(update(Job).where(*self._held(claim.id, worker_id, claim.attempt))
                               .values(status=JobStatus.queued, attempts=Job.attempts - 1, worker_id=None,
                                       started_at=None, lease_expires_at=None, heartbeat_at=None, progress=None)
                               .returning(Job.id)).first()
        return row is not None

    def crashed(self, claim: Claim, worker_id: str, cause: str) -> JobStatus | None:
        """A solve process died (``cause`` says how): re-queue the job while attempts remain, else fail it.

        The claim used up an attempt, and so does the crash. A job whose cancel was requested ends cancelled. One
        guarded ``UPDATE``; returns the job's new status, or None if this worker no longer holds the job."""
        now = self.db_now()
        cancel = Job.cancel_requested.is_(True)
        retry = and_(Job.attempts < Job.max_attempts, ~cancel)
        status = case((cancel, literal(JobStatus.cancelled.value)), (retry, literal(JobStatus.queued.value)),
                      else_=literal(JobStatus.failed.value))
        error = case(
            (cancel, literal(f"cancelled ({cause})")),
            (retry, literal(f"{cause}; the job crashed on attempt {claim.attempt} of ")
             + cast(Job.max_attempts, String) + literal(" and was re-queued")),
            else_=literal(f"{cause}; the job crashed on its last attempt ({claim.attempt} of ")
            + cast(Job.max_attempts, String) + literal(")"))
        with self.engine.begin() as conn:
            row = conn.execute(update(Job).where(*self._held(claim.id, worker_id, claim.attempt))
                               .values(status=status, error=error, lease_expires_at=None,
                                       worker_id=case((retry, null()), else_=Job.worker_id),
                                       progress=case((retry, null()), else_=Job.progress),
                                       finished_at=case((retry, null()), else_=now))
                               .returning(Job.status)).first()
            if row is not None and row.status == JobStatus.queued:
                counters.add(conn, [(counters.RETRIES, counters.labels_key({"cause": "crash"}))])
        return None if row is None else JobStatus(row.status)

    def requeue_expired(self, now: datetime | None = None) -> dict[str, list[str]]:
        """Sweep jobs whose lease expired (by the database's clock, or ``now``): cancelled if asked, failed when
        out of attempts, else re-queued."""
        now = now or self.db_now()
        expired = (Job.status == JobStatus.running, Job.lease_expires_at < now)
        out: dict[str, list[str]] = {}
        with self.engine.begin() as conn:
            out["cancelled"] = list(conn.execute(
                update(Job).where(*expired, Job.cancel_requested.is_(True))
                .values(status=JobStatus.cancelled, finished_at=now, lease_expires_at=None,
                        error="cancelled (its worker was lost while stopping)")
                .returning(Job.id)).scalars())
            out["failed"] = list(conn.execute(
                update(Job).where(*expired, Job.attempts >= Job.max_attempts)
                .values(status=JobStatus.failed, finished_at=now, lease_expires_at=None,
                        error=literal("worker lost (lease expired) on each of ") + cast(Job.attempts, String)
                        + literal(" attempts; giving up"))
                .returning(Job.id)).scalars())
            out["requeued"] = list(conn.execute(
                update(Job).where(*expired, Job.attempts < Job.max_attempts)
                .values(status=JobStatus.queued, worker_id=None, lease_expires_at=None, progress=None,
                        error=literal("worker lost (lease expired) on attempt ") + cast(Job.attempts, String)
                        + literal("; re-queued"))
                .returning(Job.id)).scalars())
            increments = {}
            if expired_total := sum(len(ids) for ids in out.values()):
                increments[(counters.LEASE_EXPIRIES, counters.labels_key())] = float(expired_total)
            if out["requeued"]:
                retried = counters.labels_key({"cause": "lease_expired"})
                increments[(counters.RETRIES, retried)] = float(len(out["requeued"]))
            counters.add(conn, increments)
        return out

    # --- worker registry (for /health) ----------------------------------------------------------------------

    def worker_seen(self, worker_id: str, hostname: str, pid: int, current_job_id: str | None,
                    stopped: bool = False) -> None:
        """Note that this worker is alive (by the database's clock), and what it is running (for /health)."""
        now = self.db_now()
        with self.engine.begin() as conn:
            done = conn.execute(update(Worker).where(Worker.id == worker_id)
                                .values(heartbeat_at=now, current_job_id=current_job_id,
                                        stopped_at=now if stopped else None).returning(Worker.id)).first()
            if done is None:
                conn.execute(delete(Worker).where(Worker.heartbeat_at < self.db_now(-86400.0)))
                conn.execute(insert(Worker).values(id=worker_id, hostname=hostname, pid=pid, started_at=now,
                                                   heartbeat_at=now, current_job_id=current_job_id,
                                                   stopped_at=now if stopped else None))

    def recent_workers(self, within_seconds: float) -> list[dict[str, Any]]:
        since = self.db_now(-within_seconds)
        with self.engine.connect() as conn:
            rows = conn.execute(select(*Worker.__table__.c)
                                .where(Worker.heartbeat_at >= since, Worker.stopped_at.is_(None))
                                .order_by(Worker.id)).mappings().all()
        return [dict(r) for r in rows]
