"""A stored result as the client asked for it: JSON, CSV or an OpenSim .sto table, on the grid or the frames."""

from __future__ import annotations

import json
from typing import Any

from fastapi import Response
from fastapi.responses import JSONResponse, PlainTextResponse

from solver import api

from ..report_cache import problem_data
from ..store.jsontype import deflated, json_text
from ..store.queue import Queue
from .result_formats import CSV_TABLES, STO_TABLES, result_csv, result_sto


def _attachment(name: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{name}"'}


def accepts_deflate(accept_encoding: str) -> bool:
    """Whether an ``Accept-Encoding`` header allows the ``deflate`` coding (named, or ``*``, with a q above 0)."""
    for item in accept_encoding.split(","):
        coding, _, params = item.partition(";")
        if coding.strip().lower() in ("deflate", "*"):
            weight = params.strip().lower()
            try:
                return not weight.startswith("q=") or float(weight[2:]) > 0
            except ValueError:
                return False
    return False


def stored_json(blob: bytes, accept_encoding: str) -> Response:
    """A result's JSON as stored: a compressed one as it is, with ``Content-Encoding: deflate``, to a client that
    accepts it (no decompression in the API, and a third of the bytes on the wire), else its text."""
    body = deflated(blob)
    if body is not None and accepts_deflate(accept_encoding):
        return Response(content=body, media_type="application/json",
                        headers={"Content-Encoding": "deflate", "Vary": "Accept-Encoding"})
    return Response(content=json_text(blob), media_type="application/json", headers={"Vary": "Accept-Encoding"})


def result_view(job_id: str, result: dict[str, Any], queue: Queue, format: str, table: str | None,
                at: str, trial: int | None = None) -> Response:
    """The response of GET /jobs/{id}/result for anything but the stored JSON itself (422 naming the query
    parameter when the result cannot be given so)."""
    try:
        solution, data = _solution(job_id, result, queue, format, at, trial)
        return _view(job_id, solution, data, format, table, at, "" if trial is None else f"-trial{trial}")
    except api.ProblemError as exc:
        parameter = exc.field if exc.field in ("table", "trial") else "at" if at == "frames" else "format"
        return JSONResponse(status_code=422, content={"detail": [{
            "loc": ["query", parameter], "msg": f"{exc.field}: {exc.reason}" if exc.field != parameter else exc.reason,
            "type": "problem_error", "field": parameter}]})


def _solution(job_id: str, result: dict[str, Any], queue: Queue, format: str, at: str, trial: int | None
              ) -> tuple[api.Result, api.GaitData | None]:
    try:
        return solution_of(job_id, result, queue, trial, needs_data=at == "frames" or format == "sto")
    except api.ProblemError as exc:
        if exc.field == "trial" and trial is None:
            raise api.ProblemError("trial", f"{exc.reason} for {format} or at=frames") from None
        raise


def solution_of(job_id: str, result: dict[str, Any], queue: Queue, trial: int | None, needs_data: bool
                ) -> tuple[api.Result, api.GaitData | None]:
    """The solution of a stored result and, when ``needs_data``, its problem: the job's own, or for a calibration
    the ``trial``'s with its calibrated muscles (ProblemError naming ``trial`` when it is missing or wrong)."""
    if result.get("kind") != "calibration":
        if trial is not None:
            raise api.ProblemError("trial", "is only for calibration jobs")
        return api.Result.from_dict(result), problem_data(queue, job_id) if needs_data else None
    results = result.get("results") or []
    if trial is None:
        raise api.ProblemError("trial", f"a calibration job has {len(results)} trial solutions; give trial=0.."
                                        f"{len(results) - 1}")
    if trial >= len(results):
        raise api.ProblemError("trial", f"is {trial}, but the calibration has {len(results)} trials")
    data = None
    if needs_data:
        request = queue.problem(job_id)[1] or {}
        data = api.GaitData.from_dict(api.calibrated_problem(request["trials"][trial], result))
    return api.Result.from_dict(results[trial]), data


def _view(job_id: str, solution: api.Result, data: api.GaitData | None, format: str, table: str | None, at: str,
          label: str = "") -> Response:
    allowed = CSV_TABLES if format == "csv" else STO_TABLES if format == "sto" else (None,)
    if table not in (None, *allowed):
        raise api.ProblemError("table", f"{table!r} is not a {format} table; choose one of "
                                        f"{', '.join(t for t in allowed if t)}")
    if at == "frames":
        if data is None:
            raise api.ProblemError("problem.time", "is needed to resample a result at the problem's frames")
        solution = api.at_frames(solution, data.time)
    suffix = label + ("" if at == "grid" else "-frames")
    if format == "csv":
        table = table or "muscles"
        return PlainTextResponse(result_csv(solution, table), media_type="text/csv",
                                 headers=_attachment(f"{job_id}-{table}{suffix}.csv"))
    if format == "sto":
        table = table or "states"
        return PlainTextResponse(result_sto(solution, table, data), media_type="text/plain",
                                 headers=_attachment(f"{job_id}-{table}{suffix}.sto"))
    return Response(content=json.dumps(solution.to_dict(), separators=(",", ":")), media_type="application/json")
