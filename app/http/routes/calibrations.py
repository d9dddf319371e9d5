"""/calibrations: submit a calibration (muscle-tendon parameters estimated over several trials) as a job.

It is a job like any other (``kind: calibration``): poll ``GET /jobs/{id}``, cancel ``POST /jobs/{id}/cancel``,
fetch ``GET /jobs/{id}/result`` (the estimated parameters, the calibrated muscles, each trial's fits and
solution).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Response
from fastapi.responses import JSONResponse

from solver import api

from ... import submission
from ..auth import UNAUTHORIZED, CallerDep
from ..deps import QueueDep, SettingsDep
from ..errors import field_error
from ..fast_json import OrjsonRoute
from ..schemas import CALIBRATION_EXAMPLE, QUOTA_RESPONSE, CalibrationCreate, ErrorResponse, JobOut

router = APIRouter(prefix="/calibrations", tags=["calibrations"], responses=UNAUTHORIZED, route_class=OrjsonRoute)

NewCalibration = Annotated[CalibrationCreate, Body(openapi_examples={
    "two trials": {"summary": "two trials of one subject, two parameters of one muscle",
                   "value": CALIBRATION_EXAMPLE}})]


@router.post("", status_code=202, response_model=JobOut, summary="Submit a calibration",
             responses={422: {"model": ErrorResponse, "description": "invalid request; `field` names the field, "
                                                                      "trials[i].<field> inside a trial"},
                        413: {"model": ErrorResponse}, **QUOTA_RESPONSE})
def create_calibration(calibration: NewCalibration, queue: QueueDep, settings: SettingsDep, caller: CallerDep,
                       response: Response) -> JobOut | JSONResponse:
    """Validate the trials, parameters and tracking, then queue the calibration (202 with its Location)."""
    request = calibration.model_dump(exclude={"max_attempts"}, exclude_none=True, by_alias=True)
    try:
        row = submission.submit_calibration(queue, settings, request, calibration.max_attempts, owner=caller.key_id)
    except api.ProblemError as exc:  # the fields are the request's own (no problem. prefix)
        return field_error(exc.field, exc.reason, "problem_error")
    response.headers["Location"] = f"/jobs/{row['id']}"
    return JobOut.from_row(row)
