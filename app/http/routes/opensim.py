"""POST /jobs/import (OpenSim files as multipart/form-data, imported by a worker) and GET /jobs/{id}/problem."""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

from fastapi import APIRouter, File, Form, HTTPException, Response, UploadFile
from fastapi.responses import JSONResponse

from solver import api

from ... import request_checks, submission
from ...store.models import UNFINISHED
from ..auth import UNAUTHORIZED, CallerDep
from ..deps import QueueDep, SettingsDep
from ..errors import field_error
from ..schemas import QUOTA_RESPONSE, ErrorResponse, JobOut

router = APIRouter(prefix="/jobs", tags=["jobs"], responses=UNAUTHORIZED)

_422 = {422: {"model": ErrorResponse, "description": "invalid form; `field` names the form field"}}
_501 = {501: {"model": ErrorResponse, "description": "this service cannot import OpenSim files (no opensim extra)"}}

OptionalUpload = Annotated[UploadFile | None, File(description="EMG envelopes (.mot/.sto), one column per channel")]
Names = Annotated[str | None, Form(description="comma-separated names")]


def _text(role: str, upload: UploadFile) -> tuple[str, str]:
    """An uploaded file's name and text; refused (ProblemError on the role) when it is not UTF-8 text."""
    request_checks.check_text(upload.filename or role, role, name=True)
    try:
        return upload.filename or role, upload.file.read().decode("utf-8")
    except UnicodeDecodeError:
        raise api.ProblemError(role, f"{upload.filename or role} is not a text file (UTF-8)") from None


def _names(value: str | None) -> list[str] | None:
    return [n.strip() for n in value.split(",") if n.strip()] if value else None


def _options(text: str) -> dict[str, Any]:
    try:
        options = json.loads(text or "{}")
    except json.JSONDecodeError as exc:
        raise api.ProblemError("options", f"must be a JSON object: {exc.msg}") from None
    if not isinstance(options, dict):
        raise api.ProblemError("options", "must be a JSON object")
    return options


@router.post("/import", status_code=202, response_model=JobOut,
             responses={**_422, **_501, 413: {"model": ErrorResponse}, **QUOTA_RESPONSE},
             summary="Submit OpenSim files")
def create_import_job(
    queue: QueueDep, settings: SettingsDep, caller: CallerDep, response: Response,
    model: Annotated[UploadFile, File(description="OpenSim model (.osim)")],
    ik: Annotated[UploadFile, File(description="inverse kinematics (.mot)")],
    id: Annotated[UploadFile, File(description="inverse dynamics (.sto)")],  # noqa: A002 - the form field
    method: Annotated[str, Form(description=f"one of {', '.join(api.METHODS)}")],
    options: Annotated[str, Form(description="method options as JSON text")] = "{}",
    emg: OptionalUpload = None,
    grf: Annotated[UploadFile | None, File(description="ground reaction forces (.mot), for the option "
                                                      "joint_loads")] = None,
    external_loads: Annotated[UploadFile | None, File(description="OpenSim ExternalLoads (.xml) applying grf "
                                                                 "(its datafile is the grf upload)")] = None,
    ultrasound: OptionalUpload = None,
    side: Annotated[Literal["r", "l", "both"] | None, Form(description="leg(s) for the default dofs")] = None,
    dofs: Names = None,
    start: Annotated[float | None, Form(description="first time (s)")] = None,
    end: Annotated[float | None, Form(description="last time (s)")] = None,
    muscles: Names = None,
    emg_map: Annotated[str | None, Form(description="CHANNEL=MUSCLE pairs, comma-separated (CHANNEL=M1+M2: one "
                                                    "channel for several muscles)")] = None,
    us_map: Annotated[str | None, Form(description="COLUMN=MUSCLE pairs of the ultrasound file, comma-separated")
                      ] = None,
    us_unit: Annotated[Literal["m", "mm", "cm"], Form(description="unit of the ultrasound fiber lengths")] = "m",
    name: Annotated[str | None, Form(description="the problem's name (default: the IK file's stem)")] = None,
    max_attempts: Annotated[int | None, Form(ge=1, le=100)] = None,
) -> JobOut | JSONResponse:
    """Store the files with a queued job; a worker imports them (OpenSim never runs in the API), then solves.
    GET /jobs/{id}/problem returns the imported problem; an import error fails the job with its reason."""
    if not api.opensim_available():
        raise HTTPException(status_code=501, detail="this service cannot import OpenSim files: its opensim extra "
                                                    "is not installed (pip install '.[opensim]'); GET /methods "
                                                    "says opensim_import: false")
    try:
        for field, text in (("name", name), ("dofs", dofs), ("muscles", muscles), ("emg_map", emg_map),
                            ("us_map", us_map)):
            if text is not None:
                request_checks.check_text(text, field, name=field == "name")
        files = {role: _text(role, upload) for role, upload in
                 (("model", model), ("ik", ik), ("id", id), ("emg", emg), ("ultrasound", ultrasound), ("grf", grf),
                  ("external_loads", external_loads))
                 if upload is not None}
        choices = {"side": side, "dofs": _names(dofs), "start": start, "end": end, "muscles": _names(muscles),
                   "emg_map": _names(emg_map), "us_map": _names(us_map), "us_unit": us_unit, "name": name}
        row = submission.submit_import(queue, settings, files, choices, method, _options(options), max_attempts,
                                 owner=caller.key_id)
    except api.ProblemError as exc:
        return field_error(exc.field, exc.reason, "problem_error")
    response.headers["Location"] = f"/jobs/{row['id']}"
    return JobOut.from_row(row)


@router.get("/{job_id}/problem", responses={200: {"description": "the job's problem (gait data)", "content": {
    "application/json": {}}}, 404: {"model": ErrorResponse}, 409: {"model": ErrorResponse}}, summary="Job problem")
def get_problem(job_id: str, queue: QueueDep, caller: CallerDep) -> Response:
    """The submitted or imported problem; 409 for an import job whose files are not imported (yet)."""
    row, problem = queue.problem(job_id, caller.scope)
    if row is None:
        raise HTTPException(status_code=404, detail=f"job {job_id} not found")
    if not problem:
        why = ("its OpenSim files are imported when a worker starts it" if row["status"] in UNFINISHED
               else f"its OpenSim files were not imported ({row['error'] or row['status']})")
        raise HTTPException(status_code=409, detail=f"job {job_id} is {row['status']}; {why}")
    return Response(content=json.dumps(problem, separators=(",", ":")), media_type="application/json")
