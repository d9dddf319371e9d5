"""/batches: submit many jobs at once (one per trial), follow them together, cancel them, download every result."""

from __future__ import annotations

from typing import Annotated

import anyio.to_thread
from fastapi import APIRouter, Body, HTTPException, Response
from fastapi.responses import JSONResponse, StreamingResponse

from solver import api

from ... import submission
from ..auth import UNAUTHORIZED, CallerDep
from ..batch_zip import chunks, zip_file
from ..deps import QueueDep, SettingsDep
from ..errors import field_error
from ..fast_json import OrjsonRoute
from ..schemas import BATCH_EXAMPLE, QUOTA_RESPONSE, BatchCreate, BatchOut, ErrorResponse

router = APIRouter(prefix="/batches", tags=["batches"], responses=UNAUTHORIZED, route_class=OrjsonRoute)

_404 = {404: {"model": ErrorResponse, "description": "no such batch"}}
NewBatch = Annotated[BatchCreate, Body(openapi_examples={"two trials": {"summary": "two static solves",
                                                                         "value": BATCH_EXAMPLE}})]


def _not_found(batch_id: str) -> HTTPException:
    return HTTPException(status_code=404, detail=f"batch {batch_id} not found")


@router.post("", status_code=202, response_model=BatchOut, summary="Submit a batch of jobs",
             responses={422: {"model": ErrorResponse, "description": "invalid request; `field` names the field, "
                                                                      "jobs[i].<field> inside a job"},
                        413: {"model": ErrorResponse}, **QUOTA_RESPONSE})
def create_batch(batch: NewBatch, queue: QueueDep, settings: SettingsDep, caller: CallerDep,
                 response: Response) -> BatchOut | JSONResponse:
    """Validate every job, then queue them all (202 with the batch, its job ids and its Location)."""
    jobs = [dict(job) for job in batch.jobs]  # the validated fields as they are: model_dump would deep-copy problems
    try:
        row, rows = submission.submit_batch(queue, settings, jobs, owner=caller.key_id, priority=batch.priority,
                                            name=batch.name, admin=caller.admin)
    except api.ProblemError as exc:  # the fields are the request's own (jobs[i].problem...)
        return field_error(exc.field, exc.reason, "problem_error")
    response.headers["Location"] = f"/batches/{row['id']}"
    return BatchOut.from_rows(row, rows)


@router.get("/{batch_id}", response_model=BatchOut, responses=_404, summary="Batch status")
def get_batch(batch_id: str, queue: QueueDep, caller: CallerDep) -> BatchOut:
    """The batch's status, its jobs' counts by status, the share finished, and every job."""
    row, jobs = queue.batch(batch_id, caller.scope)
    if row is None:
        raise _not_found(batch_id)
    return BatchOut.from_rows(row, jobs)


@router.delete("/{batch_id}", response_model=BatchOut, responses=_404, summary="Cancel a batch")
def cancel_batch(batch_id: str, queue: QueueDep, caller: CallerDep) -> BatchOut:
    """Cancel every job that has not finished: queued ones at once, running ones within a few seconds."""
    if not queue.cancel_batch(batch_id, caller.scope):
        raise _not_found(batch_id)
    row, jobs = queue.batch(batch_id, caller.scope)
    return BatchOut.from_rows(row, jobs)


@router.get("/{batch_id}/results", summary="Every result of a batch, as a zip", responses={
    200: {"description": "a zip: per job `NNN-<name>/` with result.json, muscles.csv, dofs.csv and the OpenSim "
                         ".sto tables; trials.csv (trial, time, muscle, excitation, activation, force) of every "
                         "trial; batch.json", "content": {"application/zip": {"schema": {"type": "string",
                                                                                         "format": "binary"}}}},
    **_404, 409: {"model": ErrorResponse, "description": "some job of the batch is still queued or running"}},
    response_class=StreamingResponse)
async def get_batch_results(batch_id: str, queue: QueueDep, caller: CallerDep) -> StreamingResponse:
    """One download of every result once every job has finished (jobs without a result are listed in batch.json)."""
    row, jobs = await anyio.to_thread.run_sync(queue.batch, batch_id, caller.scope)
    if row is None:
        raise _not_found(batch_id)
    out = BatchOut.from_rows(row, jobs)
    unfinished = out.counts["queued"] + out.counts["running"]
    if unfinished:
        raise HTTPException(status_code=409, detail=f"batch {batch_id} has {unfinished} unfinished jobs; wait for "
                                                    "them or cancel the batch (DELETE /batches/{id})")
    file = await anyio.to_thread.run_sync(zip_file, out.model_dump(mode="json"), jobs, queue)
    return StreamingResponse(chunks(file), media_type="application/zip",
                             headers={"Content-Disposition": f'attachment; filename="batch-{batch_id}.zip"'})
