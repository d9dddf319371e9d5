"""Limits on a request's header fields, answered 431 (Request Header Fields Too Large).

Two parts, because the bytes must be bounded before any header is parsed and the count can only be
known after: :func:`limited_protocol` is the uvicorn HTTP protocol of ``mrs serve`` (httptools) that
stops reading a request head longer than the byte limit (httptools itself buffers a header of any
size), and :class:`HeaderLimit` is the ASGI middleware that refuses too many header fields, or a head
over the byte limit that arrived within one read (it works under any ASGI server).
"""

from __future__ import annotations

import asyncio
import json
from typing import Any, Awaitable, Callable

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

Scope = dict[str, Any]
Message = dict[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]

#: Seconds a refused connection stays open, discarding what the client still sends, so that it reads
#: the 431 before the close (closing with unread input would reset the connection and lose the answer).
LINGER_SECONDS = 1.0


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


class HeaderLimitedProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol that answers 431 once a request head grows past ``max_head_bytes``.

    Bytes are counted from the end of one request's head to the end of the next one's; while a head is
    incomplete everything fed to the parser belongs to it, so the memory it takes stays within the limit
    plus one read. The refused connection discards further input for :data:`LINGER_SECONDS`, then closes.
    """

    max_head_bytes = 64 * 1024

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._head_open = True  # between the end of a head and the end of its message, False
        self._head_bytes = 0
        self._refused = False

    def data_received(self, data: bytes) -> None:
        if self._refused:
            return
        if self._head_open:
            self._head_bytes += len(data)
        super().data_received(data)
        if self._head_open and self._head_bytes > self.max_head_bytes and not self.transport.is_closing():
            self._refuse(too_many_bytes(self.max_head_bytes, f"more than {self.max_head_bytes}"))

    def on_headers_complete(self) -> None:
        self._head_open, self._head_bytes = False, 0
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self._head_open = True

    def _refuse(self, reason: str) -> None:
        """Answer 431, stop parsing, and close the connection after the linger."""
        self._refused = True
        self.logger.warning("Refused a request head over %d bytes from %s.", self.max_head_bytes, self.client)
        body = refusal_body(reason)
        head = [b"HTTP/1.1 431 Request Header Fields Too Large\r\n"]
        head += [name + b": " + value + b"\r\n" for name, value in self.server_state.default_headers]
        head += [b"content-type: application/json\r\n", b"content-length: " + str(len(body)).encode() + b"\r\n",
                 b"connection: close\r\n\r\n"]
        self.transport.write(b"".join(head) + body)
        if self.transport.can_write_eof():
            self.transport.write_eof()
        asyncio.get_running_loop().call_later(LINGER_SECONDS, self.transport.close)


def limited_protocol(max_head_bytes: int) -> type[HeaderLimitedProtocol]:
    """The protocol class for ``uvicorn.Config(http=...)`` with this byte limit on a request head."""
    return type("HeaderLimitedProtocol", (HeaderLimitedProtocol,), {"max_head_bytes": max_head_bytes})
