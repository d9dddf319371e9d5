"""The uvicorn HTTP protocol of ``mrs serve``: httptools, answering 431 once a request head passes a byte limit.

httptools buffers a header of any size before it hands it over, so the limit is enforced on the bytes fed to
the parser, before any header is complete (:mod:`app.http.headerlimit` counts the fields once they are).
"""

from __future__ import annotations

import asyncio
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from .headerlimit import refusal_body, too_many_bytes

#: Seconds a refused connection stays open, discarding what the client still sends, so that it reads
#: the 431 before the close (closing with unread input would reset the connection and lose the answer).
LINGER_SECONDS = 1.0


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
