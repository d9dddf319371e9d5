"""/health and /methods: whether the service can work, and what it can solve."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException

from solver import api

from ...store.models import JobStatus
from ..deps import QueueDep, SettingsDep
from ..schemas import ErrorResponse, Health, Methods, WorkerOut

router = APIRouter(tags=["service"])


@router.get("/health", response_model=Health, responses={503: {"model": ErrorResponse}}, summary="Health")
def get_health(queue: QueueDep, settings: SettingsDep) -> Health:
    """200 when the database answers; also the queue depth and the workers seen recently."""
    try:
        counts = queue.counts()
        # A worker beats every heartbeat_seconds: three missed beats mean it is dead (e.g. SIGKILLed).
        workers = queue.recent_workers(min(settings.worker_seen_seconds, 3 * settings.heartbeat_seconds))
    except Exception as exc:  # noqa: BLE001 - any database failure means unhealthy
        raise HTTPException(status_code=503, detail=f"database unavailable: {type(exc).__name__}") from exc
    return Health(status="ok", database=queue.engine.dialect.name, queue=counts, queue_depth=counts[JobStatus.queued],
                  workers_active=len(workers), workers=[WorkerOut(**w) for w in workers])


@router.get("/methods", response_model=Methods, summary="Methods and their options")
def list_methods() -> Methods:
    """Every method the solver offers, with each option's default, kind and allowed values."""
    return Methods(methods=list(api.METHODS), options=api.describe_options(), opensim_import=api.opensim_available())


@router.get("/formulations", deprecated=True, include_in_schema=False)
def list_formulations() -> dict[str, Any]:
    """Deprecated: GET /methods under its old name and body (``formulations`` for ``methods``)."""
    return {"formulations": list(api.METHODS), "options": api.describe_options()}
