"""/health and /methods: whether the service can work, and what it can solve."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from solver import api

from ...store.models import JobStatus
from ..auth import OptionalCallerDep
from ..deps import QueueDep, SettingsDep
from ..schemas import ErrorResponse, Health, Methods, WorkerOut

router = APIRouter(tags=["service"])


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


@router.get("/methods", response_model=Methods, summary="Methods and their options")
def list_methods() -> Methods:
    """Every method the solver offers, with each option's default, kind and allowed values."""
    return Methods(methods=list(api.METHODS), options=api.describe_options(), opensim_import=api.opensim_available())
