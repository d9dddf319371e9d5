"""POST /batches/import: the OpenSim files of many trials in one multipart request, one import job per trial,
queued as one batch (followed, cancelled and downloaded like any batch, see routes/batches.py).

The form is POST /jobs/import's, once per trial: ``trials[i].<field>`` is trial i's field, and a top-level field
is every trial's unless the trial gives its own (a subject's model and method once, each trial's IK and ID).
Each trial is checked by the single import's own code (:func:`opensim.form_fields` types it,
:func:`opensim.import_choices` and :func:`submission.checked_import` check it), and errors name the field as
the client sent it.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import anyio.to_thread
from fastapi import APIRouter, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ConfigDict, ValidationError, create_model
from starlette.datastructures import UploadFile

from solver import api

from ... import submission
from ...config import Settings
from ...store.queue import NewJob, Queue
from ..auth import UNAUTHORIZED, Caller, CallerDep
from ..deps import QueueDep, SettingsDep
from ..errors import field_error, field_to_loc
from ..schemas import PRIORITY_HELP, QUOTA_RESPONSE, BatchOut, ErrorResponse
from . import opensim

router = APIRouter(prefix="/batches", tags=["batches"], responses=UNAUTHORIZED)

#: POST /jobs/import's form fields: name -> (annotated type, default).
FIELDS = opensim.form_fields()
FILES = opensim.FILE_ROLES
#: One trial's text fields, typed and constrained as POST /jobs/import's.
TrialText = create_model("ImportTrialText", __config__=ConfigDict(extra="forbid"),
                         **{name: spec for name, spec in FIELDS.items() if name not in FILES})
#: Fields only a trial gives: its recordings, and its name (a top-level ``name`` names the batch).
OWN = ("ik", "id", "emg", "ultrasound", "grf", "name")
#: Fields of the batch itself, top level only.
BATCH = ("name", "priority")
SHARED = tuple(name for name in FIELDS if name not in OWN)
_TRIAL = re.compile(r"trials\[(\d+)\]\.(.*)", re.DOTALL)
_ROOT = re.compile(r"[^.\[]*")
_INTEGER = re.compile(r"[+-]?\d{1,3}")
Part = str | UploadFile


def _description(name: str) -> str:
    return next(m.description for m in FIELDS[name][0].__metadata__ if getattr(m, "description", None))


def _file(description: str) -> dict[str, Any]:
    return {"type": "string", "format": "binary", "description": description}


def _request_body() -> dict[str, Any]:
    """The form in the OpenAPI docs: the shared fields, trials 0 and 1 spelled out, every trial field by pattern."""
    text = TrialText.model_json_schema()["properties"]
    properties: dict[str, Any] = {}
    for name in SHARED:
        schema = _file("") if name in FILES else {k: v for k, v in text[name].items() if k != "title"}
        schema["description"] = f"{_description(name)}; every trial's, unless trials[i].{name} gives its own"
        properties[name] = schema
    properties["name"] = {"type": "string", "maxLength": 200, "description": "the batch's name (the study)"}
    properties["priority"] = {"type": "integer", "minimum": -10, "maximum": 10, "default": 0,
                              "description": f"{PRIORITY_HELP}; every job of the batch gets it"}
    for i in (0, 1):
        properties[f"trials[{i}].ik"] = _file(f"trial {i}'s inverse kinematics (.mot); trials are numbered from 0 "
                                              "without gaps, trials[i].ik for trial i")
        properties[f"trials[{i}].id"] = _file(f"trial {i}'s inverse dynamics (.sto)")
        properties[f"trials[{i}].name"] = {"type": "string", "maxLength": 200, "description": (
            f"trial {i}'s name: its job's and its problem's, and its folder in the results zip (default: its IK "
            "file's stem)")}
    trial_files = "|".join(FILES)
    trial_text = "|".join(name for name in FIELDS if name not in FILES)
    patterns = {
        rf"^trials\[[0-9]+\]\.({trial_files})$": _file("trial i's file of that role (as POST /jobs/import's); "
                                                       "trials[i].model replaces the shared model"),
        rf"^trials\[[0-9]+\]\.({trial_text})$": {"type": "string", "description": "trial i's own value of that "
                                                                                  "field (as POST /jobs/import's)"}}
    schema = {"type": "object", "required": ["trials[0].ik", "trials[0].id"], "properties": properties,
              "patternProperties": patterns, "additionalProperties": False}
    return {"required": True, "content": {"multipart/form-data": {"schema": schema}}}


class _Form:
    """The request's parts split into the top-level fields and each trial's (``trials[i].<field>``)."""

    def __init__(self, parts: list[tuple[str, Part]], most: int) -> None:
        self.shared: dict[str, Part] = {}
        self.trials: dict[int, dict[str, Part]] = {}
        for key, value in parts:
            match = _TRIAL.fullmatch(key)
            if match is None:
                self._put(self.shared, key, key, value)
                continue
            digits, field = match.groups()
            index = int(digits) if len(digits) <= 9 else most  # a huge index is too many trials, not a crash
            if index >= most:
                raise api.ProblemError("trials", f"must hold 1 to {most} trials (MRS_MAX_BATCH_JOBS), got {key}")
            if field not in FIELDS:
                raise api.ProblemError(key, f"unknown field; a trial takes {', '.join(FIELDS)}")
            self._put(self.trials.setdefault(index, {}), field, f"trials[{index}].{field}", value)
        for key in self.shared:
            if key in OWN and key not in BATCH:
                raise api.ProblemError(key, f"is each trial's own: send trials[0].{key}, trials[1].{key}, ...")
            if key not in SHARED and key not in BATCH:
                raise api.ProblemError(key, f"unknown field; every trial's: {', '.join(SHARED)}; the batch's: "
                                            "name, priority; one trial's: trials[i].<field>")
        self.size = max(self.trials, default=-1) + 1

    @staticmethod
    def _put(into: dict[str, Part], field: str, key: str, value: Part) -> None:
        if field in into:
            raise api.ProblemError(key, "is given twice")
        into[field] = value

    def trial(self, i: int) -> dict[str, Part]:
        """Trial i's fields: the shared ones with the trial's own over them."""
        return {**{k: v for k, v in self.shared.items() if k in SHARED}, **self.trials.get(i, {})}


class _Trial:
    """Checks trial i, naming a refused field as the client sent it: ``trials[i].<field>`` when the trial gave
    it, else the top-level field (with the trial it was refused for)."""

    def __init__(self, form: _Form, i: int) -> None:
        self.i, self.own, self.fields = i, form.trials.get(i, {}), form.trial(i)
        self.many = form.size > 1

    def named(self, field: str, reason: str) -> tuple[str, str]:
        if _ROOT.match(field).group() in self.own:
            return f"trials[{self.i}].{field}", reason
        return field, f"{reason} (in trials[{self.i}])" if self.many else reason

    def refuse(self, field: str, reason: str) -> api.ProblemError:
        return api.ProblemError(*self.named(field, reason))

    def files(self, read: dict[int, tuple[str, str]]) -> dict[str, tuple[str, str]]:
        """The trial's uploads, role -> (file name, text); an upload shared by every trial is read once."""
        files = {}
        for role in FILES:
            upload = self.fields.get(role)
            if upload is None:
                if FIELDS[role][1] is not ...:  # optional
                    continue
                if role in OWN:
                    raise api.ProblemError(f"trials[{self.i}].{role}", "is required")
                raise self.refuse(role, f"is required: send {role} for every trial, or trials[i].{role}")
            if not isinstance(upload, UploadFile):
                raise self.refuse(role, "must be a file (a form part with a filename)")
            if id(upload) not in read:
                try:
                    read[id(upload)] = opensim.read_upload(role, upload)
                except api.ProblemError as exc:
                    raise self.refuse(exc.field, exc.reason) from None
            files[role] = read[id(upload)]
        return files

    def text(self) -> dict[str, Any]:
        """The trial's text fields, typed as POST /jobs/import types them (an empty field is not sent)."""
        values = {}
        for key, value in self.fields.items():
            if key in FILES:
                continue
            if isinstance(value, UploadFile):
                raise self.refuse(key, "must be a text field, not a file")
            if value != "":
                values[key] = value
        try:
            return TrialText.model_validate(values).model_dump()
        except ValidationError as exc:
            errors = []
            for error in exc.errors():
                field, msg = self.named(".".join(str(part) for part in error["loc"]), error["msg"])
                errors.append({"loc": ("body", *field_to_loc(field)), "msg": msg, "type": error["type"]})
            raise RequestValidationError(errors) from None

    def job(self, settings: Settings, read: dict[int, tuple[str, str]]) -> NewJob:
        """The trial's import job, checked as POST /jobs/import checks one."""
        files = self.files(read)
        form = self.text()
        name = form.get("name") or Path(files["ik"][0]).stem
        try:
            opensim.check_ground_reactions(files)
            return submission.checked_import(settings, files, opensim.import_choices(form), form["method"],
                                             opensim.parse_options(form["options"]), form["max_attempts"], name)
        except api.ProblemError as exc:
            raise self.refuse(exc.field, exc.reason) from None


def _priority(value: Part | None) -> int:
    if value is None or value == "":
        return 0
    if not isinstance(value, str) or not _INTEGER.fullmatch(value.strip()):
        raise api.ProblemError("priority", "must be an integer from -10 to 10")
    return int(value)


def _batch_name(value: Part | None) -> str | None:
    if isinstance(value, UploadFile):
        raise api.ProblemError("name", "must be a text field, not a file")
    return value or None


def _submit(parts: list[tuple[str, Part]], queue: Queue, settings: Settings, caller: Caller
            ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Check the batch, then every trial, then queue them all (nothing is queued when one is refused)."""
    form = _Form(parts, settings.max_batch_jobs)
    priority, name = _priority(form.shared.get("priority")), _batch_name(form.shared.get("name"))
    submission.check_batch(settings, form.size, priority, name, caller.admin, field="trials")
    read: dict[int, tuple[str, str]] = {}
    jobs = [_Trial(form, i).job(settings, read) for i in range(form.size)]
    return submission.enqueue_batch(queue, settings, jobs, owner=caller.key_id, priority=priority, name=name)


@router.post("/import", status_code=202, response_model=BatchOut, summary="Submit a batch of OpenSim imports",
             openapi_extra={"requestBody": _request_body()},
             responses={422: {"model": ErrorResponse, "description": "invalid form; `field` names the form field "
                                                                      "(trials[i].<field> for a trial's own)"},
                        413: {"model": ErrorResponse}, **QUOTA_RESPONSE,
                        501: {"model": ErrorResponse, "description": "this service cannot import OpenSim files "
                                                                     "(no opensim extra)"}})
async def create_import_batch(request: Request, queue: QueueDep, settings: SettingsDep, caller: CallerDep,
                              response: Response) -> BatchOut | JSONResponse:
    """One import job per trial, as POST /jobs/import makes one, queued as one batch (202 with the batch and
    its job ids). Give the shared fields once (`model`, `method`, `options`, `side`, ...) and each trial's
    files as `trials[i].ik`, `trials[i].id` (optional `trials[i].emg`, `.grf`, ...); `trials[i].<field>` sets
    any field for trial i alone. Every trial is checked before any is queued; the whole request is limited by
    MRS_MAX_BODY_BYTES, the trials by MRS_MAX_BATCH_JOBS."""
    opensim.require_opensim()
    media = request.headers.get("content-type", "")
    if not media.lower().startswith("multipart/form-data"):
        return field_error("body", f"must be sent as multipart/form-data (it was {media or 'none'})", "form_invalid")
    most = settings.max_batch_jobs + 1  # the form parser's own limits stay above the batch's
    async with request.form(max_files=len(FILES) * most, max_fields=len(FIELDS) * most + len(BATCH)) as form:
        try:
            row, rows = await anyio.to_thread.run_sync(_submit, list(form.multi_items()), queue, settings, caller)
        except api.ProblemError as exc:
            return field_error(exc.field, exc.reason, "problem_error")
    response.headers["Location"] = f"/batches/{row['id']}"
    return BatchOut.from_rows(row, rows)
