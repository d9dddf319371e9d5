"""A stored result as the client asked for it: JSON, CSV or an OpenSim .sto table, on the grid or the frames."""

from __future__ import annotations

import json
from typing import Any

from fastapi import Response
from fastapi.responses import JSONResponse, PlainTextResponse

from solver import api

from ..report_cache import problem_data
from ..store.queue import Queue
from .result_formats import CSV_TABLES, STO_TABLES, result_csv, result_sto


def _attachment(name: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{name}"'}


def result_view(job_id: str, result: dict[str, Any], queue: Queue, format: str, table: str | None,
                at: str) -> Response:
    """The response of GET /jobs/{id}/result for anything but the stored JSON itself (422 naming the query
    parameter when the result cannot be given so)."""
    try:
        return _view(job_id, result, queue, format, table, at)
    except api.ProblemError as exc:
        parameter = "table" if exc.field == "table" else "at" if at == "frames" else "format"
        return JSONResponse(status_code=422, content={"detail": [{
            "loc": ["query", parameter], "msg": f"{exc.field}: {exc.reason}" if exc.field != parameter else exc.reason,
            "type": "problem_error", "field": parameter}]})


def _view(job_id: str, result: dict[str, Any], queue: Queue, format: str, table: str | None, at: str) -> Response:
    allowed = CSV_TABLES if format == "csv" else STO_TABLES if format == "sto" else (None,)
    if table not in (None, *allowed):
        raise api.ProblemError("table", f"{table!r} is not a {format} table; choose one of "
                                        f"{', '.join(t for t in allowed if t)}")
    solution = api.Result.from_dict(result)
    data = problem_data(queue, job_id) if at == "frames" or format == "sto" else None
    if at == "frames":
        if data is None:
            raise api.ProblemError("problem.time", "is needed to resample a result at the problem's frames")
        solution = api.at_frames(solution, data.time)
    suffix = "" if at == "grid" else "-frames"
    if format == "csv":
        table = table or "muscles"
        return PlainTextResponse(result_csv(solution, table), media_type="text/csv",
                                 headers=_attachment(f"{job_id}-{table}{suffix}.csv"))
    if format == "sto":
        table = table or "states"
        return PlainTextResponse(result_sto(solution, table, data), media_type="text/plain",
                                 headers=_attachment(f"{job_id}-{table}{suffix}.sto"))
    return Response(content=json.dumps(solution.to_dict(), separators=(",", ":")), media_type="application/json")
