"""Long polling: requests that wait for their job to finish share one database query per tick.

``GET /jobs/{id}?wait=S`` answers as soon as the job has finished (or after ``S`` seconds with its current
state), so a client learns of the end within a tick instead of within its own polling interval, with one request
per wait instead of many. However many requests wait in an API process, one background task asks the database
every ``TICK_SECONDS`` which of their jobs are still unfinished; it runs only while someone waits. On SQLite a
tick asks only after some commit since the last one (:class:`~app.store.watch.ChangeProbe`) or a new waiter.
"""

from __future__ import annotations

import asyncio
import logging

from sqlalchemy import Engine
from starlette.concurrency import run_in_threadpool

from ..store.watch import ChangeProbe, still_unfinished

log = logging.getLogger("mrs.api")

#: How often the waiting requests' jobs are looked up (the extra latency a long poll adds is half of it on average).
TICK_SECONDS = 0.01
#: The longest wait a request may ask for (seconds); proxies commonly cut idle requests after 60 s.
MAX_WAIT_SECONDS = 30.0


class JobWatcher:
    """Waiters by job id, and the task that wakes them when their job is no longer queued or running."""

    def __init__(self, engine: Engine, tick_seconds: float = TICK_SECONDS) -> None:
        self.engine = engine
        self.tick_seconds = tick_seconds
        self._waiters: dict[str, list[asyncio.Event]] = {}
        self._task: asyncio.Task | None = None
        self._probe = ChangeProbe(engine)
        #: A waiter came since the last query: its job may have finished before the probe's last look.
        self._new_waiter = False

    async def wait_finished(self, job_id: str, timeout: float) -> bool:
        """Wait until the job has finished (or is gone), at most ``timeout`` seconds; whether it has."""
        event = asyncio.Event()
        self._waiters.setdefault(job_id, []).append(event)
        self._new_waiter = True
        if self._task is None or self._task.done():
            self._task = asyncio.create_task(self._watch())
        try:
            await asyncio.wait_for(event.wait(), timeout)
            return True
        except asyncio.TimeoutError:
            return False
        finally:
            waiting = self._waiters.get(job_id, [])
            if event in waiting:
                waiting.remove(event)
            if not waiting:
                self._waiters.pop(job_id, None)

    async def _watch(self) -> None:
        """Every tick while anyone waits: wake the waiters of the jobs that have finished."""
        while self._waiters:
            await asyncio.sleep(self.tick_seconds)
            if not (self._probe.changed() or self._new_waiter):
                continue  # no commit since the last query: every waited job is as it was
            self._new_waiter = False
            ids = list(self._waiters)
            try:
                unfinished = await run_in_threadpool(still_unfinished, self.engine, ids)
            except Exception:  # noqa: BLE001 - a database hiccup: the waiters time out or the next tick answers
                log.exception("long poll: looking up %d jobs failed", len(ids))
                continue
            for job_id in ids:
                if job_id not in unfinished:
                    for event in self._waiters.pop(job_id, []):
                        event.set()
