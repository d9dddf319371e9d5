"""What a solve is doing before IPOPT's first iteration, for whoever watches it: a long step (a compile of the
model's point functions) is announced with :func:`announce`, and a listener set with :func:`listening` (the
service's solve process, ``mrs solve``) hears it. Without a listener an announcement costs nothing."""

from __future__ import annotations

from contextlib import contextmanager
from contextvars import ContextVar
from typing import Callable, Iterator

#: The listener of the solve running in this context (None: nobody listens).
_listener: ContextVar[Callable[[str], None] | None] = ContextVar("mrs_phase_listener", default=None)


def announce(text: str) -> None:
    """Tell the listener, if any, that the solve now does ``text`` (a short sentence, e.g. why it takes long)."""
    listener = _listener.get()
    if listener is not None:
        listener(text)


@contextmanager
def listening(listener: Callable[[str], None]) -> Iterator[None]:
    """Within the block, every announcement goes to ``listener``."""
    token = _listener.set(listener)
    try:
        yield
    finally:
        _listener.reset(token)
