"""422 responses that name the offending field, in FastAPI's ``detail`` list format plus ``field``."""

from __future__ import annotations

import re
from typing import Any, Sequence

from fastapi import Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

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


def field_error(field: str, reason: str, kind: str = "value_error", status_code: int = 422,
                where: str = "body") -> JSONResponse:
    """One error naming ``field`` (a path inside the request body)."""
    loc: list[str | int] = [where, *field_to_loc(field)] if field != where else [where]
    return JSONResponse(status_code=status_code,
                        content={"detail": [{"loc": loc, "msg": reason, "type": kind, "field": field}]})


async def validation_error_handler(_request: Request, exc: RequestValidationError) -> JSONResponse:
    details: list[dict[str, Any]] = []
    for error in exc.errors():
        item = {k: v for k, v in error.items() if k in ("loc", "msg", "type", "input", "ctx")}
        if "input" in item and len(repr(item["input"])) > 200:
            item.pop("input")  # do not echo large payloads
        item["field"] = loc_to_field(error.get("loc", ()))
        details.append(item)
    return JSONResponse(status_code=422, content=jsonable_encoder({"detail": details}))
