"""Exception handlers: every 422 names the offending field, in FastAPI's ``detail`` list format plus ``field``.

``api.ProblemError`` (raised by the solver's validation and the service's own rules) and FastAPI's
request validation errors both answer ``{"detail": [{"loc", "msg", "type", "field", ...}]}``.
"""

from __future__ import annotations

import re
from typing import Any, Sequence

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from solver import api

from ..quota import QuotaExceeded
from ..request_checks import shorten

_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def field_to_loc(field: str) -> list[str | int]:
    """``problem.muscles[2].name`` -> ``["problem", "muscles", 2, "name"]``."""
    return [int(index) if index else name for name, index in _PART.findall(field)]


def loc_to_field(loc: Sequence[str | int]) -> str:
    """``["body", "problem", "muscles", 2]`` -> ``problem.muscles[2]`` (``body`` alone for the whole body)."""
    parts = list(loc)
    if parts and parts[0] in ("body", "query", "path", "header"):
        where, parts = parts[0], parts[1:]
        if where == "body" and (not parts or isinstance(parts[0], int)):
            return "body"
        if not parts:
            return str(where)
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def request_field(problem_field: str) -> str:
    """The request-body path of a ``ProblemError`` field (the solver names fields inside the problem)."""
    if problem_field in ("method", "problem", "options", "priority") or problem_field.startswith("options."):
        return problem_field
    return f"problem.{problem_field}"


def field_error(field: str, reason: str, kind: str) -> JSONResponse:
    """A 422 naming ``field`` (a path inside the request body)."""
    field, reason = shorten(field, 200), shorten(reason, 500)  # never echo a huge key or value back
    loc: list[str | int] = ["body", *field_to_loc(field)] if field != "body" else ["body"]
    return JSONResponse(status_code=422,
                        content={"detail": [{"loc": loc, "msg": reason, "type": kind, "field": field}]})


async def problem_error_handler(_request: Request, exc: api.ProblemError) -> JSONResponse:
    return field_error(request_field(exc.field), exc.reason, "problem_error")


_FORMS = ("multipart/", "application/x-www-form-urlencoded")


async def body_parse_error_handler(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    """The bare 400s for a body FastAPI's JSON or Starlette's form parser gave up on become 422s saying why."""
    if exc.status_code == 400 and exc.detail == "There was an error parsing the body":
        return field_error("body", "is not JSON this service can read: nested too deeply, a number with too "
                                   "many digits, or not UTF-8", "json_invalid")
    if exc.status_code == 400 and request.headers.get("content-type", "").lower().startswith(_FORMS):
        return field_error("body", f"is not a form this service can read: {exc.detail}", "form_invalid")
    return await http_exception_handler(request, exc)


async def validation_error_handler(request: Request, exc: RequestValidationError) -> JSONResponse:
    details: list[dict[str, Any]] = []
    for error in exc.errors():
        item = {k: v for k, v in error.items() if k in ("loc", "msg", "type", "input", "ctx")}
        if "input" in item and len(repr(item["input"])) > 200:
            item.pop("input")  # do not echo large payloads
        item["field"] = loc_to_field(error.get("loc", ()))
        item["msg"] = shorten(str(item.get("msg", "")), 500)
        media = request.headers.get("content-type", "")
        if item["field"] == "body" and "json" not in media:
            item["msg"] += f"; the body must be sent as Content-Type: application/json (it was {media or 'none'})"
        details.append(item)
    return JSONResponse(status_code=422, content=jsonable_encoder({"detail": details}))


async def quota_error_handler(_request: Request, exc: QuotaExceeded) -> JSONResponse:
    headers = {"Retry-After": str(exc.retry_after)} if exc.retry_after is not None else None
    return JSONResponse(status_code=429, headers=headers, content={"detail": [{
        "loc": ["body"], "msg": str(exc), "type": "quota_exceeded", "field": "body"}]})


def install(app: FastAPI) -> None:
    """Register the handlers on ``app``."""
    app.add_exception_handler(QuotaExceeded, quota_error_handler)
    app.add_exception_handler(api.ProblemError, problem_error_handler)
    app.add_exception_handler(RequestValidationError, validation_error_handler)
    app.add_exception_handler(StarletteHTTPException, body_parse_error_handler)
