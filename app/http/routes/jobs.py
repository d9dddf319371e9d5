"""/jobs: submit (validated before anything is queued), inspect, list, cancel, delete, fetch results."""

from __future__ import annotations

import json
from typing import Annotated, Literal

from fastapi import APIRouter, Body, HTTPException, Query, Response
from fastapi.responses import JSONResponse, PlainTextResponse

from solver import api

from ..deps import QueueDep, SettingsDep
from ..errors import field_error
from ..export import result_csv
from ...store.models import UNFINISHED, JobStatus
from ..schemas import ErrorResponse, JobCreate, JobList, JobOut

router = APIRouter(prefix="/jobs", tags=["jobs"])

_422 = {422: {"model": ErrorResponse, "description": "invalid request; `field` names the offending field",
              "content": {"application/json": {"example": {"detail": [{
                  "loc": ["body", "problem", "muscles", 2, "optimal_fiber_length"],
                  "msg": "must be positive, got -0.1", "type": "problem_error",
                  "field": "problem.muscles[2].optimal_fiber_length"}]}}}}}
_404 = {404: {"model": ErrorResponse, "description": "no such job"}}
_409 = {409: {"model": ErrorResponse, "description": "the job is not in a state that allows this"}}


def _problem_field(field: str) -> str:
    if field == "method":
        return "method"
    if field == "options" or field.startswith("options."):
        return field
    return "problem" if field == "problem" else f"problem.{field}"


def _not_found(job_id: str) -> HTTPException:
    return HTTPException(status_code=404, detail=f"job {job_id} not found")


@router.post("", status_code=202, response_model=JobOut, responses={**_422, 413: {"model": ErrorResponse}},
             summary="Submit a solve")
def create_job(job: Annotated[JobCreate, Body(openapi_examples={
                   "static": {"summary": "static optimization", "value": JobCreate.model_config["json_schema_extra"]["examples"][0]},
                   "dynamic": {"summary": "De Groote 2016, implicit fiber length",
                               "value": JobCreate.model_config["json_schema_extra"]["examples"][1]}})],
               queue: QueueDep, settings: SettingsDep, response: Response) -> JobOut | JSONResponse:
    """Validate the problem, method and options, then queue the job (202 with its Location)."""
    options = dict(job.options)
    limit = options.get("max_wall_time")
    cap = settings.max_time_limit
    if cap is not None and isinstance(limit, (int, float)) and not isinstance(limit, bool) and limit > cap:
        return field_error("options.max_wall_time", f"must be at most {cap:g} s on this service, got {limit:g}")
    try:
        data, _settings = api.validate(job.problem, job.method, options)
    except api.ProblemError as exc:
        return field_error(_problem_field(exc.field), exc.reason, "problem_error")
    summary = {"name": data.name, "frames": data.n_frames, "dofs": data.n_dofs, "muscles": data.n_muscles}
    row = queue.enqueue(job.problem, job.method, options, summary,
                        max_attempts=job.max_attempts or settings.max_attempts)
    response.headers["Location"] = f"/jobs/{row['id']}"
    return JobOut.from_row(row)


@router.get("", response_model=JobList, summary="List jobs")
def list_jobs(queue: QueueDep,
              status: Annotated[list[JobStatus] | None, Query(description="filter; may repeat")] = None,
              limit: Annotated[int, Query(ge=1, le=500)] = 50,
              offset: Annotated[int, Query(ge=0)] = 0) -> JobList:
    """Jobs newest first, optionally only those with the given statuses."""
    rows, total = queue.list(status or (), limit=limit, offset=offset)
    next_offset = offset + len(rows) if offset + len(rows) < total else None
    return JobList(items=[JobOut.from_row(r) for r in rows], total=total, limit=limit, offset=offset,
                   next_offset=next_offset)


@router.get("/{job_id}", response_model=JobOut, responses=_404, summary="Job status")
def get_job(job_id: str, queue: QueueDep) -> JobOut:
    """Status, timestamps, attempts, error and (while running) IPOPT progress."""
    row = queue.get(job_id)
    if row is None:
        raise _not_found(job_id)
    return JobOut.from_row(row)


@router.get("/{job_id}/result", responses={
    200: {"description": "the solver's result object (or CSV)", "content": {
        "application/json": {"example": {"method": "static", "status": "converged", "converged": True,
                                         "objective": 1.23, "time": [0.0, 0.01], "muscles": ["vasti"],
                                         "activations": [[0.1], [0.12]], "tendon_forces": [[500.0], [600.0]],
                                         "stats": {"iterations": 12}, "settings": {}}},
        "text/csv": {"example": "time,muscle,excitation,activation,tendon_force,fiber_length,fiber_velocity\n"
                                "0.0,vasti,,0.1,500.0,,\n"}}},
    **_404, **_409}, summary="Job result")
def get_result(job_id: str, queue: QueueDep,
               format: Annotated[Literal["json", "csv"], Query(description="json or tidy csv")] = "json",
               table: Annotated[Literal["muscles", "dofs"], Query(description="csv rows per muscle or per dof")] = "muscles",
               ) -> Response:
    """The result (also for failed and cancelled jobs that kept one); 409 while queued or running."""
    row, text = queue.result_json(job_id)
    if row is None:
        raise _not_found(job_id)
    if text is None:
        if row["status"] in UNFINISHED:
            raise HTTPException(status_code=409, detail=f"job {job_id} is {row['status']}; no result yet")
        raise HTTPException(status_code=409, detail=f"job {job_id} is {row['status']} and has no result")
    if format == "csv":
        return PlainTextResponse(result_csv(json.loads(text), table), media_type="text/csv",
                                 headers={"Content-Disposition": f'attachment; filename="{job_id}-{table}.csv"'})
    return Response(content=text, media_type="application/json")


@router.post("/{job_id}/cancel", response_model=JobOut, responses={**_404, **_409}, summary="Cancel a job")
def cancel_job(job_id: str, queue: QueueDep) -> JobOut:
    """A queued job is cancelled at once; a running one is asked to stop (within a few seconds)."""
    outcome, row = queue.cancel(job_id)
    if outcome == "missing":
        raise _not_found(job_id)
    if outcome == "finished":
        raise HTTPException(status_code=409, detail=f"job {job_id} already finished ({row['status']})")
    return JobOut.from_row(row)


@router.delete("/{job_id}", status_code=204, responses={**_404, **_409}, summary="Delete a finished job")
def delete_job(job_id: str, queue: QueueDep) -> Response:
    """Remove a finished job and its result (cancel a queued or running job first)."""
    outcome = queue.delete(job_id)
    if outcome == "missing":
        raise _not_found(job_id)
    if outcome == "unfinished":
        raise HTTPException(status_code=409, detail=f"job {job_id} is not finished; cancel it first")
    return Response(status_code=204)

