"""/jobs: submit (validated before anything is queued), inspect, list, cancel, delete, fetch results."""

from __future__ import annotations

from typing import Annotated, Any, Literal

import orjson
from fastapi import APIRouter, Body, HTTPException, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from ... import submission
from ...report_cache import job_report
from ...store.jsontype import json_text
from ...store.models import UNFINISHED, JobStatus
from ..auth import UNAUTHORIZED, CallerDep
from ..deps import QueueDep, SettingsDep
from ..fast_json import OrjsonRoute
from ..job_watch import MAX_WAIT_SECONDS, TICK_SECONDS
from ..result_formats import CSV_TABLES, STO_TABLES
from ..result_views import result_view, stored_json
from ..schemas import JOB_CREATE_EXAMPLES, QUOTA_RESPONSE, RESULT_RESPONSE, ErrorResponse, JobCreate, JobList, JobOut

router = APIRouter(prefix="/jobs", tags=["jobs"], responses=UNAUTHORIZED, route_class=OrjsonRoute)

_422 = {422: {"model": ErrorResponse, "description": "invalid request; `field` names the offending field",
              "content": {"application/json": {"example": {"detail": [{
                  "loc": ["body", "problem", "muscles", 2, "optimal_fiber_length"],
                  "msg": "must be positive, got -0.1", "type": "problem_error",
                  "field": "problem.muscles[2].optimal_fiber_length"}]}}}}}
_404 = {404: {"model": ErrorResponse, "description": "no such job"}}
_409 = {409: {"model": ErrorResponse, "description": "the job is not in a state that allows this"}}

NewJob = Annotated[JobCreate, Body(openapi_examples=JOB_CREATE_EXAMPLES)]
StatusFilter = Annotated[list[JobStatus] | None, Query(description="filter; may repeat")]
Limit = Annotated[int, Query(ge=1, le=500)]
Offset = Annotated[int, Query(ge=0, le=10**9)]
ResultFormat = Annotated[Literal["json", "csv", "sto"], Query(description="json, tidy csv or an OpenSim .sto table")]
ResultTable = Annotated[Literal[CSV_TABLES + STO_TABLES] | None, Query(
    description="csv: muscles (default) or dofs; sto: activations, excitations, tendon_forces, fiber_lengths, "
                "reserves or states (default; OpenSim state paths)")]
SampledAt = Annotated[Literal["grid", "frames"], Query(
    description="grid: the solver's points (a dynamic method's collocation grid); frames: resampled at the "
                "problem's own frames")]
TrialIndex = Annotated[int | None, Query(ge=0, le=99, description=(
    "a calibration job: the trial (0-based) whose solution to give, with its calibrated muscles; without it "
    "the JSON is the whole calibration"))]


def _not_found(job_id: str) -> HTTPException:
    return HTTPException(status_code=404, detail=f"job {job_id} not found")


@router.post("", status_code=202, response_model=JobOut,
             responses={**_422, 413: {"model": ErrorResponse}, **QUOTA_RESPONSE}, summary="Submit a solve")
async def create_job(job: NewJob, queue: QueueDep, settings: SettingsDep, caller: CallerDep,
                     response: Response) -> JobOut:
    """Validate the problem, method and options, then queue the job (202 with its Location)."""
    row = await run_in_threadpool(submission.submit, queue, settings, job.problem, job.method, job.options,
                                  job.max_attempts, owner=caller.key_id, priority=job.priority, admin=caller.admin)
    response.headers["Location"] = f"/jobs/{row['id']}"
    return JobOut.from_row(row)


@router.get("", response_model=JobList, summary="List jobs")
def list_jobs(queue: QueueDep, caller: CallerDep, status: StatusFilter = None, limit: Limit = 50,
              offset: Offset = 0) -> JobList:
    """Jobs newest first, optionally only those with the given statuses."""
    rows, total = queue.list(status or (), limit=limit, offset=offset, scope=caller.scope)
    return JobList.page(rows, total, limit, offset)


WaitSeconds = Annotated[float, Query(ge=0, le=MAX_WAIT_SECONDS, description=(
    "long polling: while the job is queued or running, answer as soon as it finishes, or after this many seconds "
    "with its current state (0: at once). One request per wait instead of polling, and the end is known within "
    f"{TICK_SECONDS * 1000:.0f} ms"))]


@router.get("/{job_id}", response_model=JobOut, responses=_404, summary="Job status")
async def get_job(job_id: str, queue: QueueDep, settings: SettingsDep, caller: CallerDep, request: Request,
                  wait: WaitSeconds = 0) -> JobOut:
    """Status, timestamps, attempts, error and (while running) IPOPT progress; ``wait`` to wait for the end."""
    row = await run_in_threadpool(queue.get, job_id, caller.scope)
    if row is None:
        raise _not_found(job_id)
    wait = min(wait, settings.max_wait_seconds)
    if wait > 0 and row["status"] in UNFINISHED:
        await request.app.state.job_watcher.wait_finished(job_id, wait)
        row = await run_in_threadpool(queue.get, job_id, caller.scope)
        if row is None:  # deleted meanwhile
            raise _not_found(job_id)
    return JobOut.from_row(row)


@router.get("/{job_id}/result", responses={**RESULT_RESPONSE, **_404, **_409, **_422}, summary="Job result")
async def get_result(job_id: str, queue: QueueDep, caller: CallerDep, request: Request, format: ResultFormat = "json",
                     table: ResultTable = None, at: SampledAt = "grid", trial: TrialIndex = None) -> Response:
    """The result (also for failed and cancelled jobs that kept one); 409 while queued or running.

    A calibration job's result is the calibration; ``trial`` selects one trial's solution (every format). The
    JSON comes compressed (``Content-Encoding: deflate``) to a client that accepts it."""
    row, blob = await run_in_threadpool(queue.result_blob, job_id, caller.scope)
    if row is None:
        raise _not_found(job_id)
    if blob is None:
        why = "; no result yet" if row["status"] in UNFINISHED else " and has no result"
        raise HTTPException(status_code=409, detail=f"job {job_id} is {row['status']}{why}")
    if format == "json" and at == "grid" and trial is None:
        return stored_json(blob, request.headers.get("accept-encoding", ""))
    return await run_in_threadpool(lambda: result_view(job_id, orjson.loads(json_text(blob)), queue, format, table,
                                                       at, trial))


@router.post("/{job_id}/cancel", response_model=JobOut, responses={**_404, **_409}, summary="Cancel a job")
def cancel_job(job_id: str, queue: QueueDep, caller: CallerDep) -> JobOut:
    """A queued job is cancelled at once; a running one is asked to stop (within a few seconds)."""
    outcome, row = queue.cancel(job_id, caller.scope)
    if outcome == "missing":
        raise _not_found(job_id)
    if outcome == "finished":
        raise HTTPException(status_code=409, detail=f"job {job_id} already finished ({row['status']})")
    return JobOut.from_row(row)


@router.delete("/{job_id}", status_code=204, responses={**_404, **_409}, summary="Delete a finished job")
def delete_job(job_id: str, queue: QueueDep, caller: CallerDep) -> Response:
    """Remove a finished job and its result (cancel a queued or running job first)."""
    outcome = queue.delete(job_id, caller.scope)
    if outcome == "missing":
        raise _not_found(job_id)
    if outcome == "unfinished":
        raise HTTPException(status_code=409, detail=f"job {job_id} is not finished; cancel it first")
    return Response(status_code=204)


@router.get("/{job_id}/report", responses={**_404, 409: {"model": ErrorResponse, "description": "queued or running"}},
            summary="Trust report of a finished job")
def get_report(job_id: str, queue: QueueDep, caller: CallerDep) -> dict[str, Any]:
    """Checks of the result (convergence, torque balance, reserves, saturation, fibers, ...) and the worst verdict."""
    row, report = job_report(queue, job_id, caller.scope)
    if row is None:
        raise _not_found(job_id)
    if report is None:
        raise HTTPException(status_code=409, detail=f"job {job_id} is {row['status']}; no report yet")
    return report
