"""The API keys as this API process last read them, trusted for ``MRS_KEY_CACHE_SECONDS``.

Every request names its caller; without this each one would cost a key look-up (a query, and a thread hop to
run it) on top of its own work, while a client polls the same key several times a second. The price: a key
created or revoked (and the first key of an open service) takes effect within that many seconds.
"""

from __future__ import annotations

import time
from typing import Any

from starlette.concurrency import run_in_threadpool

from ..store.keys import KeyStore


class KeyCache:
    """:class:`KeyStore`'s ``lookup`` and ``any_active``, remembered for ``seconds`` (0: asked every time).

    Only active keys are remembered, so unknown tokens cannot fill it; ``max_keys`` bounds it all the same."""

    def __init__(self, store: KeyStore, seconds: float, max_keys: int = 4096) -> None:
        self.store = store
        self.seconds = seconds
        self.max_keys = max_keys
        self._keys: dict[str, tuple[float, dict[str, Any]]] = {}
        self._any_active: tuple[float, bool] = (float("-inf"), False)

    async def lookup(self, token: str) -> dict[str, Any] | None:
        """The active key of ``token`` (its public fields), or None."""
        now = time.monotonic()
        cached = self._keys.get(token)
        if cached is not None and cached[0] > now:
            return cached[1]
        key = await run_in_threadpool(self.store.lookup, token)
        if key is None:
            self._keys.pop(token, None)
        elif self.seconds > 0:
            if len(self._keys) >= self.max_keys:
                self._keys = {t: entry for t, entry in self._keys.items() if entry[0] > now}
                if len(self._keys) >= self.max_keys:
                    self._keys.clear()
            self._keys[token] = (now + self.seconds, key)
        return key

    async def any_active(self) -> bool:
        """Whether any key is active (none: the service is open)."""
        now = time.monotonic()
        until, active = self._any_active
        if until > now:
            return active
        active = await run_in_threadpool(self.store.any_active)
        self._any_active = (now + self.seconds, active)
        return active
