"""/jobs/{id}/report: the trust report of a finished job."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException

from ...reports import job_report
from ..auth import UNAUTHORIZED, CallerDep
from ..deps import QueueDep
from ..schemas import ErrorResponse

router = APIRouter(prefix="/jobs", tags=["jobs"], responses=UNAUTHORIZED)

_404 = {404: {"model": ErrorResponse, "description": "no such job"}}
_409 = {409: {"model": ErrorResponse, "description": "the job is queued or running"}}


@router.get("/{job_id}/report", responses={**_404, **_409}, summary="Trust report of a finished job")
def get_report(job_id: str, queue: QueueDep, caller: CallerDep) -> dict[str, Any]:
    """Checks of the result (convergence, torque balance, reserves, saturation, fibers, ...) and the worst verdict."""
    row, report = job_report(queue, job_id, caller.scope)
    if row is None:
        raise HTTPException(status_code=404, detail=f"job {job_id} not found")
    if report is None:
        raise HTTPException(status_code=409, detail=f"job {job_id} is {row['status']}; no report yet")
    return report
