"""The jobs table as a queue. Every status change is one guarded ``UPDATE ... RETURNING`` (compare-and-set).

Claiming is fair across owners (API keys): it takes the queued job of the highest ``priority`` with the lowest
``turn``. The turn is set at submission, as in fair queuing: a job's turn is one more than the larger of the
queue's head turn minus one (for the job's priority) and its owner's last queued turn, so each owner's queued
jobs are numbered 1, 2, 3, ... from the head and the owners take turns; one key's single job waits behind at most
one job of each other key's batch, not behind the whole batch (ties go to the older job). On PostgreSQL the
claim's subquery locks the job with ``FOR UPDATE SKIP LOCKED`` so concurrent claimers pass over each other; on
SQLite (WAL mode, busy timeout) the single UPDATE statement is atomic because SQLite runs one writer at a time.

A claim increments ``attempts`` and sets a lease; the worker renews the lease by heartbeat and finishes the job
only while it still holds it (same worker id and attempt, status ``running``). Expired leases are swept back to
``queued`` (or to ``failed`` once ``max_attempts`` claims were used up), and so is the job of a solve process
that crashed. Leases, heartbeats, the sweep and the retention cutoff use the database's clock, so a worker
whose clock is off can neither expire nor extend a lease wrongly. The retention delete runs at most once per
``every_seconds`` per database: the run is claimed by a guarded ``UPDATE`` of a row of ``maintenance``.
"""

from __future__ import annotations

import functools
import math
import re
import uuid
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any, Iterable, Literal

import orjson
from sqlalchemy import (
    ColumnElement,
    DateTime,
    Engine,
    Interval,
    LargeBinary,
    String,
    and_,
    bindparam,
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
    tuple_,
    type_coerce,
    update,
)

from . import counters
from .jsontype import DEFAULT_MIN_COMPRESS, CompressedJSON, JSONText, encode_sized, json_text
from .models import FINISHED, UNFINISHED, Batch, Job, JobStatus, Maintenance, Worker, utcnow

#: Columns of a job without its problem and result blobs.
JOB_COLUMNS = tuple(c for c in Job.__table__.c if c.name not in ("problem", "result", "uploads"))


@dataclass(frozen=True)
class Claim:
    """A job as handed to a worker: the lease is valid for this (worker_id, attempt) pair only."""

    id: str
    attempt: int
    method: str
    options: dict[str, Any]
    #: the stored problem's JSON text: a worker passes it on to its solve process, which parses it
    problem_json: bytes
    cancel_requested: bool
    #: an import job's files and settings (its ``problem`` is ``{}`` until imported), else None
    uploads: dict[str, Any] | None = None
    #: "solve", or "calibration" (the problem is then a calibration request)
    kind: str = "solve"

    @functools.cached_property
    def problem(self) -> dict[str, Any]:
        """The problem, parsed when first asked for (a worker's plain solve never asks)."""
        return orjson.loads(self.problem_json)


@dataclass(frozen=True)
class Finish:
    """A job's outcome to record (:meth:`Queue.finish_many`): its status, result (the JSON form), error and last
    progress."""

    claim: Claim
    status: JobStatus
    result: dict[str, Any] | None
    error: str | None
    progress: dict[str, Any] | None = None


def _claim(row: Any) -> Claim:
    """The claim of a row returned by a claiming ``UPDATE``."""
    return Claim(id=row.id, attempt=row.attempts, method=row.method, options=dict(row.options or {}),
                 problem_json=row.problem, cancel_requested=bool(row.cancel_requested), uploads=row.uploads,
                 kind=row.kind)


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    return value


_JOB_ID = re.compile(r"[0-9A-Za-z_-]{1,32}")


def _mine(job_id: str, scope: str | None, table: type[Job] | type[Batch] = Job) -> tuple:
    """WHERE terms for job (or batch) ``job_id`` if ``scope`` (an owner id; None: anyone's) may see it (none if
    malformed)."""
    if not _JOB_ID.fullmatch(job_id):
        return (false(),)  # e.g. a NUL byte, which PostgreSQL refuses in text
    return (table.id == job_id,) if scope is None else (table.id == job_id, table.owner == scope)


class _OneJob:
    """A read of one job by id, of anyone's or of one owner's, built once: a request only binds ``id`` (and
    ``owner``), so it pays neither the statement's construction nor its cache key (most of a poll's query cost)."""

    def __init__(self, *columns: Any) -> None:
        anyone = select(*JOB_COLUMNS, *columns).where(Job.id == bindparam("id"))
        self.anyone, self.owned = anyone, anyone.where(Job.owner == bindparam("owner"))

    def row(self, engine: Engine, job_id: str, scope: str | None) -> dict[str, Any] | None:
        """The job's row (None when missing, not ``scope``'s, or the id is malformed)."""
        if not _JOB_ID.fullmatch(job_id):
            return None
        stmt, params = (self.anyone, {"id": job_id}) if scope is None else (self.owned, {"id": job_id, "owner": scope})
        with engine.connect() as conn:
            row = conn.execute(stmt, params).mappings().first()
        return dict(row) if row else None


_JOB = _OneJob()
_JOB_RESULT = _OneJob(type_coerce(Job.result, LargeBinary).label("result"))  # as stored
_QUEUED_AT = (Job.status == JobStatus.queued, Job.priority == bindparam("priority"))
#: The queue head's turn, and an owner's last queued turn (an open service's jobs have no owner), at a priority.
_HEAD_TURN = select(func.min(Job.turn)).where(*_QUEUED_AT)
_OWN_TURN = select(func.max(Job.turn)).where(*_QUEUED_AT, Job.owner == bindparam("owner"))
_UNOWNED_TURN = select(func.max(Job.turn)).where(*_QUEUED_AT, Job.owner.is_(None))
_ACTIVE = select(func.count()).select_from(Job).where(Job.owner == bindparam("owner"), Job.status.in_(UNFINISHED))
_STORED = select(func.coalesce(func.sum(Job.stored_bytes), 0)).where(Job.owner == bindparam("owner"))


@dataclass(frozen=True)
class NewJob:
    """A validated job to queue (see :meth:`Queue.enqueue`); the problem may come serialized already."""

    problem: dict[str, Any] | JSONText
    method: str
    options: dict[str, Any]
    summary: dict[str, Any]
    max_attempts: int = 3
    uploads: dict[str, Any] | None = None
    stored_bytes: int = 0
    kind: str = "solve"
    name: str | None = None


class Queue:
    """Queue operations on one engine. Each method runs in its own short transaction."""

    def __init__(self, engine: Engine, compress_min_bytes: int = DEFAULT_MIN_COMPRESS) -> None:
        self.engine = engine
        self._blob = CompressedJSON(compress_min_bytes)  # writes honour MRS_COMPRESS_MIN_BYTES
        self.postgres = engine.dialect.name == "postgresql"
        self._insert_jobs = (insert(Job).values(problem=bindparam("problem_blob", type_=self._blob),
                                                uploads=bindparam("uploads_blob", type_=self._blob))
                             .returning(*JOB_COLUMNS, sort_by_parameter_order=True))

    def db_now(self, plus_seconds: float = 0.0) -> ColumnElement[datetime]:
        """The database's clock plus ``plus_seconds``, as SQL (stored as the DateTime columns store a datetime)."""
        if self.postgres:
            return func.now() + timedelta(seconds=plus_seconds) if plus_seconds else func.now()
        # SQLite keeps a DateTime as text, 'YYYY-MM-DD HH:MM:SS.ffffff' in UTC, and compares it as text; its own
        # clock has millisecond precision
        return type_coerce(func.strftime("%Y-%m-%d %H:%M:%f000", "now", f"{plus_seconds:+.3f} seconds"),
                           DateTime(timezone=True))

    def _db_later(self, name: str) -> ColumnElement[datetime]:
        """The database's clock plus the seconds bound as ``name`` (see :meth:`_later`): :meth:`db_now` for a
        statement built once and executed many times."""
        if self.postgres:
            return func.now() + bindparam(name, type_=Interval())
        return type_coerce(func.strftime("%Y-%m-%d %H:%M:%f000", "now", bindparam(name, type_=String())),
                           DateTime(timezone=True))

    def _later(self, seconds: float) -> timedelta | str:
        """The value of a :meth:`_db_later` parameter for ``seconds``."""
        return timedelta(seconds=seconds) if self.postgres else f"{seconds:+.3f} seconds"

    @functools.cached_property
    def _hot(self) -> dict[str, Any]:
        """The statements a worker runs for every job, built once: building one costs more CPU than running it."""
        held = (Job.id == bindparam("held_id"), Job.worker_id == bindparam("worker"),
                Job.attempts == bindparam("held_attempt"), Job.status == JobStatus.running)
        oldest = (select(Job.id).where(Job.status == JobStatus.queued)
                  .order_by(Job.priority.desc(), Job.turn, Job.created_at, Job.id).limit(1))
        # the next ``limit`` jobs in the fair order, picked once (a CTE: PostgreSQL may not re-run it per row), of
        # those with an attempt to spare: a worker killed while holding a bunch costs each held job an attempt
        picked = (select(Job.id).where(Job.status == JobStatus.queued, Job.attempts + 1 < Job.max_attempts)
                  .order_by(Job.priority.desc(), Job.turn, Job.created_at, Job.id).limit(bindparam("limit")))
        if self.postgres:
            oldest = oldest.with_for_update(skip_locked=True)
            picked = picked.with_for_update(skip_locked=True)
        picked = picked.cte("picked")
        now = self.db_now()
        taken = dict(status=JobStatus.running, attempts=Job.attempts + 1, worker_id=bindparam("worker"),
                     started_at=now, heartbeat_at=now, lease_expires_at=self._db_later("lease"), progress=None)
        problem_text = type_coerce(Job.problem, CompressedJSON(parse=False)).label("problem")  # parsed in the child
        returned = (Job.id, Job.attempts, Job.method, Job.options, problem_text, Job.cancel_requested, Job.uploads,
                    Job.kind)
        claim = (update(Job).where(Job.id == oldest.scalar_subquery(), Job.status == JobStatus.queued)
                 .values(**taken).returning(*returned))
        claim_many = (update(Job).where(Job.id.in_(select(picked.c.id)), Job.status == JobStatus.queued)
                      .values(**taken).returning(*returned, Job.priority, Job.turn, Job.created_at))
        progress = bindparam("new_progress", type_=Job.progress.type)
        touch = (update(Job).where(*held).values(heartbeat_at=now, lease_expires_at=self._db_later("lease"))
                 .returning(Job.cancel_requested))
        finish = (update(Job).where(*held)
                  .values(status=bindparam("new_status", type_=Job.status.type), error=bindparam("new_error"),
                          finished_at=now, lease_expires_at=None, has_result=bindparam("new_has_result"),
                          stored_bytes=Job.stored_bytes + bindparam("size"),
                          result=bindparam("blob", type_=LargeBinary())).returning(Job.id))
        head_attempts = (select(Job.attempts, Job.max_attempts).where(Job.status == JobStatus.queued)
                         .order_by(Job.priority.desc(), Job.turn, Job.created_at, Job.id).limit(1))
        return {"has_queued": select(Job.id).where(Job.status == JobStatus.queued).limit(1), "claim": claim,
                "head_attempts": head_attempts,
                "claim_many": claim_many,
                "touch": touch, "touch_progress": touch.values(progress=progress),
                "finish": finish, "finish_progress": finish.values(progress=progress)}

    # --- producers and readers -------------------------------------------------------------------

    def enqueue(self, problem: dict[str, Any] | JSONText, method: str, options: dict[str, Any], summary: dict[str, Any],
                max_attempts: int = 3, uploads: dict[str, Any] | None = None, owner: str | None = None,
                stored_bytes: int = 0, kind: str = "solve", priority: int = 0) -> dict[str, Any]:
        """Store a validated job as ``queued`` for ``owner`` (an API key id); returns its row (without blobs)."""
        job = NewJob(problem, method, options, summary, max_attempts, uploads, stored_bytes, kind)
        with self.engine.begin() as conn:
            return self._insert(conn, [job], owner, priority, None)[0]

    def enqueue_batch(self, jobs: list[NewJob], owner: str | None = None, priority: int = 0,
                      name: str | None = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """Store a batch and its validated jobs, all ``queued``, in one transaction; returns the batch's row and the
        jobs' rows (in the order given, which is also their turn order)."""
        batch = dict(id=uuid.uuid4().hex, name=name, owner=owner, priority=priority, size=len(jobs),
                     created_at=utcnow())
        with self.engine.begin() as conn:
            conn.execute(insert(Batch).values(**batch))
            rows = self._insert(conn, jobs, owner, priority, batch["id"])
        return batch, rows

    def _next_turn(self, conn: Any, owner: str | None, priority: int) -> int:
        """The turn after which ``owner``'s next job goes: the larger of the head's turn minus one and the owner's
        last queued turn (among queued jobs of ``priority``)."""
        head = conn.execute(_HEAD_TURN, {"priority": priority}).scalar_one()
        own = (conn.execute(_UNOWNED_TURN, {"priority": priority}) if owner is None
               else conn.execute(_OWN_TURN, {"priority": priority, "owner": owner})).scalar_one()
        return max(0 if head is None else int(head) - 1, -1 if own is None else int(own))

    def _insert(self, conn: Any, jobs: list[NewJob], owner: str | None, priority: int,
                batch_id: str | None) -> list[dict[str, Any]]:
        """Insert ``jobs`` with consecutive turns after the owner's, in one multi-row INSERT ... RETURNING."""
        base = self._next_turn(conn, owner, priority)
        now = utcnow()
        params = [dict(
            id=uuid.uuid4().hex, kind=job.kind, status=JobStatus.queued, method=job.method, options=job.options,
            summary=job.summary, problem_blob=job.problem, uploads_blob=job.uploads, has_result=False, attempts=0,
            max_attempts=job.max_attempts, cancel_requested=False, created_at=now, owner=owner,
            stored_bytes=job.stored_bytes, priority=priority, turn=base + i, batch_id=batch_id, name=job.name)
            for i, job in enumerate(jobs, start=1)]
        return [dict(row) for row in conn.execute(self._insert_jobs, params).mappings().all()]

    def batch(self, batch_id: str, scope: str | None = None) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
        """The batch (None when missing or not ``scope``'s) and its jobs in submission order."""
        with self.engine.connect() as conn:
            row = conn.execute(select(*Batch.__table__.c).where(*_mine(batch_id, scope, Batch))).mappings().first()
            if row is None:
                return None, []
            jobs = conn.execute(select(*JOB_COLUMNS).where(Job.batch_id == batch_id)
                                .order_by(Job.turn, Job.id)).mappings().all()
        return dict(row), [dict(j) for j in jobs]

    def cancel_batch(self, batch_id: str, scope: str | None = None) -> bool:
        """Cancel a batch's queued jobs at once and ask its running ones to stop; False when there is no such
        batch (of ``scope``'s)."""
        with self.engine.begin() as conn:
            found = conn.execute(select(Batch.id).where(*_mine(batch_id, scope, Batch))).first()
            if found is None:
                return False
            mine = (Job.batch_id == batch_id,)
            conn.execute(update(Job).where(*mine, Job.status == JobStatus.queued)
                         .values(status=JobStatus.cancelled, cancel_requested=True, finished_at=self.db_now(),
                                 error="cancelled before it started (its batch was cancelled)"))
            conn.execute(update(Job).where(*mine, Job.status == JobStatus.running).values(cancel_requested=True))
        return True

    def get(self, job_id: str, scope: str | None = None) -> dict[str, Any] | None:
        """The job (None when missing or not ``scope``'s: an owner id, None for every job)."""
        return _JOB.row(self.engine, job_id, scope)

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
        row, blob = self.result_blob(job_id, scope)
        return row, None if blob is None else json_text(blob)

    def result_blob(self, job_id: str, scope: str | None = None) -> tuple[dict[str, Any] | None, bytes | None]:
        """The job row and its result as stored (tagged bytes: :mod:`app.store.jsontype`; None when there is no
        result), for a caller that can pass a compressed result on as it is."""
        data = _JOB_RESULT.row(self.engine, job_id, scope)
        if data is None:
            return None, None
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
            active = conn.execute(_ACTIVE, {"owner": owner}).scalar_one()
            stored = conn.execute(_STORED, {"owner": owner}).scalar_one()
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

    def queued_by_priority(self) -> dict[int, int]:
        """How many jobs wait at each priority (the default priority 0 always present)."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(Job.priority, func.count()).where(Job.status == JobStatus.queued)
                                .group_by(Job.priority)).all()
        return {0: 0} | {int(priority): int(n) for priority, n in rows}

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
            return conn.execute(self._hot["has_queued"]).first() is not None

    def claim_next(self, worker_id: str, lease_seconds: float) -> Claim | None:
        """Atomically take the next queued job in the fair order (highest priority, lowest turn, oldest), or None
        when the queue is empty."""
        with self.engine.begin() as conn:
            row = conn.execute(self._hot["claim"], {"worker": worker_id, "lease": self._later(lease_seconds)}).first()
            if row is not None:
                counters.add(conn, [(counters.CLAIMS, counters.labels_key())])
        return None if row is None else _claim(row)

    def claim_many(self, worker_id: str, lease_seconds: float, limit: int) -> list[Claim]:
        """Atomically take up to ``limit`` queued jobs, the next ones in the fair order, in that order (each with its
        own lease and attempt, as ``limit`` calls of :meth:`claim_next` would); ``[]`` when the queue is empty.
        A job on its last attempt is never held behind another in a bunch (a killed worker would fail it unstarted):
        at the head of the queue it is claimed alone."""
        if limit <= 1:
            claim = self.claim_next(worker_id, lease_seconds)
            return [] if claim is None else [claim]
        with self.engine.begin() as conn:
            head = conn.execute(self._hot["head_attempts"]).first()
            if head is None:
                return []
            last_attempt = head.attempts + 1 >= head.max_attempts
            rows = [] if last_attempt else conn.execute(self._hot["claim_many"], {
                "worker": worker_id, "lease": self._later(lease_seconds), "limit": limit}).all()
            if rows:
                counters.add(conn, {(counters.CLAIMS, counters.labels_key()): float(len(rows))})
        if not rows:  # the head is on its last attempt (or was just taken): one job, as claim_next takes it
            claim = self.claim_next(worker_id, lease_seconds)
            return [] if claim is None else [claim]
        rows.sort(key=lambda row: (-row.priority, row.turn, row.created_at, row.id))
        return [_claim(row) for row in rows]

    def _held(self, claim_id: str, worker_id: str, attempt: int):  # noqa: ANN202 - SQL expression list
        return (Job.id == claim_id, Job.worker_id == worker_id, Job.attempts == attempt,
                Job.status == JobStatus.running)

    def touch(self, claim: Claim, worker_id: str, lease_seconds: float,
              progress: dict[str, Any] | None = None) -> bool | None:
        """Renew the lease (and store progress); returns cancel_requested, or None if the lease was lost."""
        params: dict[str, Any] = {"held_id": claim.id, "worker": worker_id, "held_attempt": claim.attempt,
                                  "lease": self._later(lease_seconds)}
        if progress is not None:
            params["new_progress"] = _finite(progress)
        with self.engine.begin() as conn:
            row = conn.execute(self._hot["touch" if progress is None else "touch_progress"], params).first()
        return None if row is None else bool(row.cancel_requested)

    def touch_many(self, claims: list[Claim], worker_id: str, lease_seconds: float,
                   progress: tuple[str, dict[str, Any]] | None = None) -> dict[str, bool | None]:
        """Renew the leases of ``claims`` in one transaction (storing ``progress``, a (job id, progress) pair, on its
        job); for each job id, cancel_requested, or None if its lease was lost."""
        if not claims:
            return {}
        lease = self._later(lease_seconds)
        out: dict[str, bool | None] = {claim.id: None for claim in claims}
        others = [claim for claim in claims if progress is None or claim.id != progress[0]]
        with self.engine.begin() as conn:
            if progress is not None and progress[0] in out:
                current = next(claim for claim in claims if claim.id == progress[0])
                row = conn.execute(self._hot["touch_progress"], {
                    "held_id": current.id, "worker": worker_id, "held_attempt": current.attempt, "lease": lease,
                    "new_progress": _finite(progress[1])}).first()
                if row is not None:
                    out[current.id] = bool(row.cancel_requested)
            if others:
                held = (tuple_(Job.id, Job.attempts).in_([(claim.id, claim.attempt) for claim in others]),
                        Job.worker_id == worker_id, Job.status == JobStatus.running)
                rows = conn.execute(update(Job).where(*held)
                                    .values(heartbeat_at=self.db_now(), lease_expires_at=self._db_later("lease"))
                                    .returning(Job.id, Job.cancel_requested), {"lease": lease}).all()
                out.update({row.id: bool(row.cancel_requested) for row in rows})
        return out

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
        end = Finish(claim, status, result, error, progress)
        with self.engine.begin() as conn:
            row = conn.execute(*self._finish_statement(end, worker_id)).first()
            if row is not None:
                counters.add(conn, counters.solve_observations(claim.method, result))
        return row is not None

    def _finish_statement(self, end: Finish, worker_id: str) -> tuple[Any, dict[str, Any]]:
        """The guarded ``UPDATE`` that records ``end``, and its parameters."""
        assert end.status in FINISHED
        result = end.result
        blob, size = (None, 0) if result is None else encode_sized(result, self._blob.min_compress)
        params: dict[str, Any] = {"held_id": end.claim.id, "worker": worker_id, "held_attempt": end.claim.attempt,
                                  "new_status": end.status, "new_error": end.error,
                                  "new_has_result": result is not None, "size": size, "blob": blob}
        if end.progress is not None:
            params["new_progress"] = _finite(end.progress)
        return self._hot["finish" if end.progress is None else "finish_progress"], params

    def finish_many(self, ends: list[Finish], worker_id: str) -> list[bool]:
        """Record several outcomes in one transaction (each as :meth:`finish` would); for each, whether this worker
        still held the job."""
        done: list[bool] = []
        increments: dict[tuple[str, str], float] = {}
        with self.engine.begin() as conn:
            for end in ends:
                row = conn.execute(*self._finish_statement(end, worker_id)).first()
                done.append(row is not None)
                if row is not None:
                    for key, value in counters.solve_observations(end.claim.method, end.result).items():
                        increments[key] = increments.get(key, 0.0) + value
            counters.add(conn, increments)
        return done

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
