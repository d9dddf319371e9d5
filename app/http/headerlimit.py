"""ASGI middleware refusing a request with too many header fields, or too many bytes of them, with 431.

It sees a request only once its head is parsed, so it cannot bound the memory a huge header takes on
the way: under ``mrs serve`` :mod:`app.http.protocol` stops reading such a head first. This catches
what that cannot know (the number of fields) and a head over the limit that arrived within one read,
under any ASGI server.
"""

from __future__ import annotations

import json
from typing import Any, Awaitable, Callable

Scope = dict[str, Any]
Message = dict[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]


def refusal_body(reason: str) -> bytes:
    """The JSON of a 431, in the service's error format (``field``: ``header``)."""
    return json.dumps({"detail": [{"loc": ["header"], "msg": reason, "type": "header_too_large",
                                   "field": "header"}]}).encode()


def too_many_bytes(limit: int, size: str) -> str:
    return f"request header fields are {size} bytes; the limit is {limit} bytes (MRS_MAX_HEADER_BYTES)"


def too_many_fields(limit: int, count: int) -> str:
    return f"request has {count} header fields; the limit is {limit} (MRS_MAX_HEADERS)"


class HeaderLimit:
    """Refuses a request with more than ``max_count`` header fields or more than ``max_bytes`` of them (431)."""

    def __init__(self, app: Callable, max_bytes: int, max_count: int) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.max_count = max_count

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            headers = scope.get("headers") or ()
            size = sum(len(name) + len(value) for name, value in headers)
            reason = (too_many_fields(self.max_count, len(headers)) if len(headers) > self.max_count
                      else too_many_bytes(self.max_bytes, str(size)) if size > self.max_bytes else None)
            if reason:
                body = refusal_body(reason)
                await send({"type": "http.response.start", "status": 431, "headers": [
                    (b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
                await send({"type": "http.response.body", "body": body})
                return
        await self.app(scope, receive, send)
