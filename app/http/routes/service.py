"""/health and /methods: whether the service can work, and what it can solve."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response

from solver import api

from ...store import counters
from ...store.models import JobStatus
from ..auth import OptionalCallerDep
from ..deps import QueueDep, SettingsDep
from ..metrics import exposition
from ..schemas import ErrorResponse, Health, Methods, WorkerOut

router = APIRouter(tags=["service"])

#: Prometheus' text exposition format.
CONTENT_TYPE = "text/plain; version=1.0.0; charset=utf-8"


#: ``{}`` in an operation's security: a caller may send no key at all (OpenAPI's optional authentication).
ANONYMOUS_ALLOWED = {"security": [{}]}


@router.get("/health", response_model=Health, responses={503: {"model": ErrorResponse}}, summary="Health",
            openapi_extra=ANONYMOUS_ALLOWED)
def get_health(queue: QueueDep, settings: SettingsDep, caller: OptionalCallerDep) -> Health:
    """200 when the database answers; also the queue depth and the workers seen recently. Open to anyone;
    a worker's current_job_id is shown to an admin key only (null for others) once API keys exist."""
    try:
        counts = queue.counts()
        # A worker beats every heartbeat_seconds: three missed beats mean it is dead (e.g. SIGKILLed).
        workers = queue.recent_workers(min(settings.worker_seen_seconds, 3 * settings.heartbeat_seconds))
    except Exception as exc:  # noqa: BLE001 - any database failure means unhealthy
        raise HTTPException(status_code=503, detail=f"database unavailable: {type(exc).__name__}") from exc
    if caller is None or not caller.admin:  # job ids are another key's business
        workers = [{**w, "current_job_id": None} for w in workers]
    return Health(status="ok", database=queue.engine.dialect.name, queue=counts, queue_depth=counts[JobStatus.queued],
                  workers_active=len(workers), workers=[WorkerOut(**w) for w in workers])


METRICS_EXAMPLE = """# HELP mrs_jobs Jobs in the database by status.
# TYPE mrs_jobs gauge
mrs_jobs{status="queued"} 3.0
mrs_jobs{status="running"} 2.0
# HELP mrs_queue_depth Queued jobs by priority.
# TYPE mrs_queue_depth gauge
mrs_queue_depth{priority="0"} 3.0
# HELP mrs_claims_total Jobs claimed by a worker (each attempt once).
# TYPE mrs_claims_total counter
mrs_claims_total 41.0
# HELP mrs_retries_total Jobs re-queued for another attempt, by cause (crash of the solve process, lease expired).
# TYPE mrs_retries_total counter
mrs_retries_total{cause="crash"} 1.0
mrs_retries_total{cause="lease_expired"} 0.0
# HELP mrs_solve_seconds Seconds a finished job's solve took (the result's stats.total_seconds), by method.
# TYPE mrs_solve_seconds histogram
mrs_solve_seconds_bucket{le="0.1",method="static"} 0.0
mrs_solve_seconds_bucket{le="+Inf",method="static"} 36.0
mrs_solve_seconds_count{method="static"} 36.0
mrs_solve_seconds_sum{method="static"} 19.2
"""


@router.get("/metrics", response_class=Response, summary="Prometheus metrics", openapi_extra=ANONYMOUS_ALLOWED,
            responses={200: {"description": "the Prometheus text format (version 1.0.0 of the exposition format): "
                                            "mrs_jobs{status}, mrs_queue_depth{priority}, mrs_workers_alive, "
                                            "mrs_claims_total, mrs_retries_total{cause}, mrs_lease_expiries_total, "
                                            "and the histograms mrs_solve_seconds{method} and "
                                            "mrs_solve_iterations{method}",
                             "content": {"text/plain": {"schema": {"type": "string"}, "example": METRICS_EXAMPLE}}},
                       503: {"model": ErrorResponse, "description": "the database does not answer"}})
def get_metrics(queue: QueueDep, settings: SettingsDep, caller: OptionalCallerDep) -> Response:
    """Jobs by status, queue depth, live workers, claims, retries, lease expiries and the solve-seconds and
    iteration histograms per method, for Prometheus to scrape. Open to anyone, as /health; no job ids."""
    try:
        jobs = queue.counts()
        queued = queue.queued_by_priority()
        alive = len(queue.recent_workers(min(settings.worker_seen_seconds, 3 * settings.heartbeat_seconds)))
        stored = counters.read(queue.engine)
    except Exception as exc:  # noqa: BLE001 - any database failure means unhealthy
        raise HTTPException(status_code=503, detail=f"database unavailable: {type(exc).__name__}") from exc
    return Response(content=exposition(jobs, queued, alive, stored), media_type=CONTENT_TYPE)


@router.get("/methods", response_model=Methods, summary="Methods and their options")
def list_methods() -> Methods:
    """Every method the solver offers, with each option's default, kind and allowed values."""
    return Methods(methods=list(api.METHODS), options=api.describe_options(), opensim_import=api.opensim_available())
