"""Who is calling: an API key from ``Authorization: Bearer <token>`` or the ``mrs_key`` cookie.

With no active key the service is open (one person on loopback) and every caller acts as admin.
Once a key exists every jobs route needs one; a key sees only its own jobs, an admin key all.
Use :data:`CallerDep` in any route that reads or changes jobs (the browser pages use the cookie), and
:data:`OptionalCallerDep` in open routes that show an admin more (``/health``'s job ids).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.exc import SQLAlchemyError

from .keycache import KeyCache
from .schemas import ErrorResponse

COOKIE_NAME = "mrs_key"

#: The documented 401 of every route taking :data:`CallerDep` (its routers add it to their responses).
UNAUTHORIZED: dict[int | str, dict[str, Any]] = {401: {
    "model": ErrorResponse, "description": "no API key, or an unknown or revoked one (once any key exists)"}}

#: The two ways a request carries an API key (the security schemes of the OpenAPI document).
bearer_scheme = HTTPBearer(auto_error=False, description="an API key from `mrs keys create`")
cookie_scheme = APIKeyCookie(name=COOKIE_NAME, auto_error=False, description="the API key, for browsers")


@dataclass(frozen=True)
class Caller:
    """The authenticated caller: its key id (None when the service is open) and whether it sees every job."""

    key_id: str | None
    admin: bool
    name: str = ""

    @property
    def scope(self) -> str | None:
        """The owner to filter jobs by (None: all jobs)."""
        return None if self.admin else self.key_id


def _unauthorized(reason: str) -> HTTPException:
    return HTTPException(status_code=401, detail=reason, headers={"WWW-Authenticate": "Bearer"})


async def get_caller(request: Request,
                     bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
                     cookie: Annotated[str | None, Depends(cookie_scheme)]) -> Caller:
    """The caller of this request; 401 when keys exist and none (or an unknown one) is given. Async, and answered
    from the key cache while it is fresh, so that a request usually waits for no thread and no query here."""
    keys: KeyCache = request.app.state.key_cache
    token = bearer.credentials if bearer is not None else cookie
    if token:
        key = await keys.lookup(token)
        if key is None:
            raise _unauthorized("unknown or revoked API key")
        return Caller(key_id=key["id"], admin=bool(key["admin"]), name=key["name"])
    if await keys.any_active():
        raise _unauthorized("an API key is required: send Authorization: Bearer <token> (see `mrs keys create`)")
    return Caller(key_id=None, admin=True)


CallerDep = Annotated[Caller, Depends(get_caller)]


async def get_optional_caller(request: Request,
                              bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
                              cookie: Annotated[str | None, Depends(cookie_scheme)]) -> Caller | None:
    """The caller of an open route (``/health``): as :func:`get_caller`, but None (anonymous) instead of a 401,
    and when the key store cannot be read (the route itself then says the database is down)."""
    try:
        return await get_caller(request, bearer, cookie)
    except (HTTPException, SQLAlchemyError):
        return None


#: For routes open to anyone that show an admin (or an open service's user) more: None when anonymous.
OptionalCallerDep = Annotated[Caller | None, Depends(get_optional_caller)]
