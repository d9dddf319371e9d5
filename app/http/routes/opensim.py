"""POST /jobs/import (OpenSim files as multipart/form-data, imported by a worker) and GET /jobs/{id}/problem."""

from __future__ import annotations

import functools
import inspect
import json
import math
from typing import Annotated, Any, Literal, get_type_hints

from fastapi import APIRouter, Depends, File, Form, HTTPException, Request, Response, UploadFile, params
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

Names = Annotated[str | None, Form(description="comma-separated names")]
#: The uploaded files of an import, by form field (the roles the worker's importer takes).
FILE_ROLES = ("model", "ik", "id", "emg", "ultrasound", "grf", "external_loads")
#: The text fields whose values are names (checked as text; the comma-separated ones split into lists).
_NAME_FIELDS = ("name", "dofs", "muscles", "emg_map", "us_map")
_LISTS = ("dofs", "muscles", "emg_map", "us_map")


def require_opensim() -> None:
    """Refuse an import with 501 on a service without the opensim extra (before the form is read)."""
    if not api.opensim_available():
        raise HTTPException(status_code=501, detail="this service cannot import OpenSim files: its opensim extra "
                                                    "is not installed (pip install '.[opensim]'); GET /methods "
                                                    "says opensim_import: false")


def read_upload(role: str, upload: UploadFile) -> tuple[str, str]:
    """An uploaded file's name and text; refused (ProblemError on the role) when it is not UTF-8 text."""
    request_checks.check_file_name(upload.filename or role, role)
    try:
        return upload.filename or role, upload.file.read().decode("utf-8")
    except UnicodeDecodeError:
        raise api.ProblemError(role, f"{upload.filename or role} is not a text file (UTF-8)") from None


def check_window(start: float | None, end: float | None) -> None:
    """The time window's bounds finite (a form's float also parses nan and inf) and in order; ProblemError otherwise."""
    for field, value in (("start", start), ("end", end)):
        if value is not None and not math.isfinite(value):
            raise api.ProblemError(field, f"must be a finite time in s, got {value!r}")
    if start is not None and end is not None and end <= start:
        raise api.ProblemError("end", f"must be after start ({start:g} s), got {end:g} s")


def import_choices(form: dict[str, Any]) -> dict[str, Any]:
    """The importer's choices from the typed text fields (names checked as one-line text, lists split, each entry
    a name as a problem's are)."""
    for field in _NAME_FIELDS:
        if form.get(field) is not None:
            request_checks.check_text(form[field], field, name=field == "name")
    check_window(form.get("start"), form.get("end"))
    choices = {key: form.get(key) for key in ("side", "start", "end", "us_unit", "name")}
    choices.update({key: _entries(form[key], key) if form.get(key) else None for key in _LISTS})
    return choices


def _entries(text: str, field: str) -> list[str]:
    """A comma-separated list field's entries, each checked as a name (at most 200 characters, one line)."""
    entries = [n.strip() for n in text.split(",") if n.strip()]
    for entry in entries:
        request_checks.check_text(entry, field, name=True)
    return entries


def check_ground_reactions(files: dict[str, Any]) -> None:
    """ProblemError on ``grf`` or ``external_loads`` when one comes without the other: OpenSim applies the ground
    reactions only through the ExternalLoads file, so either alone would be stored and never used."""
    if files.get("grf") is not None and files.get("external_loads") is None:
        raise api.ProblemError("grf", "needs external_loads, the OpenSim ExternalLoads file (.xml) that says how "
                                      "the GRF file's columns apply to the model's bodies")
    if files.get("external_loads") is not None and files.get("grf") is None:
        raise api.ProblemError("external_loads", "needs grf, the ground reaction file (.mot) it applies")


@functools.cache
def known_fields() -> tuple[str, ...]:
    """POST /jobs/import's form fields, files and text alike, in the order the form declares them."""
    return tuple(form_fields())


async def part_names(request: Request) -> list[str]:
    """The names of the request's form parts (the form FastAPI has already read)."""
    return [key for key, _value in (await request.form()).multi_items()]


def check_parts(names: list[str]) -> None:
    """ProblemError on the first part the form does not take: a misspelt field would otherwise be ignored."""
    for name in names:
        if name not in known_fields():
            raise api.ProblemError(name, f"unknown field; the form takes {', '.join(known_fields())}")


def parse_options(text: str) -> dict[str, Any]:
    """The ``options`` field (JSON text) as an object; ProblemError on ``options`` otherwise."""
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
    parts: Annotated[list[str], Depends(part_names)],
    model: Annotated[UploadFile, File(description="OpenSim model (.osim)")],
    ik: Annotated[UploadFile, File(description="inverse kinematics (.mot)")],
    id: Annotated[UploadFile, File(description="inverse dynamics (.sto)")],  # noqa: A002 - the form field
    method: Annotated[str, Form(description=f"one of {', '.join(api.METHODS)}")],
    options: Annotated[str, Form(description="method options as JSON text")] = "{}",
    emg: Annotated[UploadFile | None, File(description="EMG envelopes (.mot/.sto), one column per channel")] = None,
    grf: Annotated[UploadFile | None, File(description="ground reaction forces (.mot), for the option "
                                                      "joint_loads")] = None,
    external_loads: Annotated[UploadFile | None, File(description="OpenSim ExternalLoads (.xml) applying grf "
                                                                 "(its datafile is the grf upload)")] = None,
    ultrasound: Annotated[UploadFile | None, File(description="ultrasound fiber lengths (.mot/.sto), one column "
                                                             "per muscle")] = None,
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
    max_attempts: Annotated[int | None, Form(ge=1, le=100, description="claims allowed before a job whose "
                                                                        "workers keep dying fails")] = None,
) -> JobOut | JSONResponse:
    """Store the files with a queued job; a worker imports them (OpenSim never runs in the API), then solves.
    GET /jobs/{id}/problem returns the imported problem; an import error fails the job with its reason."""
    require_opensim()
    try:
        check_parts(parts)
        form = {"side": side, "dofs": dofs, "start": start, "end": end, "muscles": muscles, "emg_map": emg_map,
                "us_map": us_map, "us_unit": us_unit, "name": name}
        choices = import_choices(form)
        files = {role: read_upload(role, upload) for role, upload in
                 (("model", model), ("ik", ik), ("id", id), ("emg", emg), ("ultrasound", ultrasound), ("grf", grf),
                  ("external_loads", external_loads))
                 if upload is not None}
        check_ground_reactions(files)
        row = submission.submit_import(queue, settings, files, choices, method, parse_options(options), max_attempts,
                                       owner=caller.key_id)
    except api.ProblemError as exc:
        return field_error(exc.field, exc.reason, "problem_error")
    response.headers["Location"] = f"/jobs/{row['id']}"
    return JobOut.from_row(row)


def form_fields() -> dict[str, tuple[Any, Any]]:
    """POST /jobs/import's form fields as :func:`create_import_job` declares them: name -> (annotated type,
    default or ``...``), files (``params.File``) and text fields alike, so other routes take the same form."""
    hints = get_type_hints(create_import_job, include_extras=True)
    fields = {}
    for name, parameter in inspect.signature(create_import_job).parameters.items():
        if any(isinstance(m, params.Form) for m in getattr(hints[name], "__metadata__", ())):
            default = ... if parameter.default is inspect.Parameter.empty else parameter.default
            fields[name] = (hints[name], default)
    return fields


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
