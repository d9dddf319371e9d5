"""Request bodies parsed with orjson: the route class of the routers that take JSON problems.

Starlette parses a JSON body with the json module; orjson parses a problem's float arrays several times faster.
A body orjson refuses goes to the json module, which reads NaN and Infinity (Python's json.dumps writes them) so
that the request checks refuse them naming the field, and answers malformed JSON with FastAPI's usual 422.
"""

from __future__ import annotations

import json
from typing import Any, Callable, Coroutine

import orjson
from fastapi import Request, Response
from fastapi.routing import APIRoute


class OrjsonRequest(Request):
    """A request whose ``json()`` is parsed by orjson, or by the json module where orjson refuses the body."""

    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            body = await self.body()
            try:
                self._json = orjson.loads(body)
            except orjson.JSONDecodeError:  # NaN, Infinity or malformed: the json module's answer
                self._json = json.loads(body)
        return self._json


class OrjsonRoute(APIRoute):
    """An APIRoute that hands its endpoint an :class:`OrjsonRequest`."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def route(request: Request) -> Response:
            return await handler(OrjsonRequest(request.scope, request.receive))

        return route
