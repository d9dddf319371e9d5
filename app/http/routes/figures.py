"""/jobs/{id}/figure.svg: a finished job's result as a static SVG figure (the optional ``figures`` extra)."""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Response
from fastapi.responses import JSONResponse

from solver import api

from ... import figures
from ...store.models import UNFINISHED
from ..auth import UNAUTHORIZED, CallerDep
from ..deps import QueueDep
from ..result_views import solution_of
from ..schemas import ErrorResponse
from .jobs import TrialIndex

router = APIRouter(prefix="/jobs", tags=["jobs"], responses=UNAUTHORIZED)

FigureKind = Annotated[Literal[figures.KINDS], Query(
    description="activations (with the excitations of a dynamic method), forces (tendon and passive, N), emg "
                "(excitations with the scaled EMG; needs an emg block), fiber-lengths (over lMopt, with ultrasound "
                "when measured), reserves (N*m, with the ID torques), metabolics (W per muscle and in total, per "
                "model), joint-loads (the reaction forces of the option joint_loads, body weights)")]

SVG_EXAMPLE = ('<?xml version="1.0" encoding="utf-8" standalone="no"?>\n<svg xmlns="http://www.w3.org/2000/svg" '
               'width="828pt" height="720pt">...</svg>\n')
FIGURE_RESPONSES: dict[int | str, dict] = {
    200: {"description": "the figure: small multiples, one panel per muscle grouped by the dof of its largest "
                         "moment arm (per dof for reserves), gait events marked; text kept as SVG text and each "
                         "curve in a group with id `<curve>-<muscle or dof>`",
          "content": {"image/svg+xml": {"schema": {"type": "string"}, "example": SVG_EXAMPLE}}},
    404: {"model": ErrorResponse, "description": "no such job"},
    409: {"model": ErrorResponse, "description": "queued or running, no result, or a kind the result has no data "
                                                 "for (e.g. emg without an emg block)"},
    422: {"model": ErrorResponse, "description": "a bad kind, or a calibration job without a valid trial"},
    501: {"model": ErrorResponse, "description": "this service cannot draw figures (no figures extra)"},
}

CACHE_SIZE = 32
_cache: OrderedDict[tuple[str, str, str, int | None], bytes] = OrderedDict()
_lock = threading.Lock()


def _conflict(detail: str) -> HTTPException:
    return HTTPException(status_code=409, detail=detail)


@router.get("/{job_id}/figure.svg", response_class=Response, responses=FIGURE_RESPONSES, summary="Result figure")
def get_figure(job_id: str, queue: QueueDep, caller: CallerDep, kind: FigureKind = "activations",
               trial: TrialIndex = None) -> Response:
    """A finished job's result as an SVG figure of ``kind`` (activations, forces, emg, fiber-lengths, reserves,
    metabolics, joint-loads); of a calibration job, the figure of one ``trial``."""
    row, text = queue.result_json(job_id, caller.scope)
    if row is None:
        raise HTTPException(status_code=404, detail=f"job {job_id} not found")
    if text is None:
        why = "; no result yet" if row["status"] in UNFINISHED else " and has no result"
        raise _conflict(f"job {job_id} is {row['status']}{why}")
    key = (job_id, str(row.get("finished_at")), kind, trial)
    with _lock:
        if (hit := _cache.get(key)) is not None:
            _cache.move_to_end(key)
            return Response(content=hit, media_type="image/svg+xml")
    try:
        result, data = solution_of(job_id, json.loads(text), queue, trial, needs_data=True)
    except api.ProblemError as exc:
        return JSONResponse(status_code=422, content={"detail": [{
            "loc": ["query", "trial"], "msg": exc.reason, "type": "problem_error", "field": "trial"}]})
    try:
        spec = figures.figure_spec(result, data, kind)
    except figures.NoFigureData as exc:
        raise _conflict(f"job {job_id}: no {kind} figure: {exc}") from None
    if not figures.available():
        raise HTTPException(status_code=501, detail=f"this service cannot draw figures: {figures.UNAVAILABLE}")
    from ...figures.draw import render

    content = render(spec, "svg")
    with _lock:
        _cache[key] = content
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return Response(content=content, media_type="image/svg+xml")
