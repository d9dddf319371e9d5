"""Trust reports of finished jobs: stored with the result by the worker (or, for older jobs, computed here
without the static comparison), kept in a small cache."""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from typing import Any

from solver import api

from .store.models import UNFINISHED
from .store.queue import Queue

CACHE_SIZE = 256

_cache: OrderedDict[tuple[str, str], dict[str, Any]] = OrderedDict()
_lock = threading.Lock()


def _key(row: dict[str, Any]) -> tuple[str, str]:
    return row["id"], str(row.get("finished_at"))


def cached_verdict(row: dict[str, Any]) -> str | None:
    """The overall verdict of a finished job when its report was already computed (None otherwise)."""
    with _lock:
        report = _cache.get(_key(row))
    return report["verdict"] if report else None


def job_report(queue: Queue, job_id: str, scope: str | None = None
               ) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """The job row and its report; the report is None while the job is queued or running (row None: no such job)."""
    row, text = queue.result_json(job_id, scope)
    if row is None or row["status"] in UNFINISHED:
        return row, None
    with _lock:
        if (hit := _cache.get(_key(row))) is not None:
            _cache.move_to_end(_key(row))
            return row, hit
    problem = queue.problem(job_id)[1] or {}
    if text is None:  # finished without an iterate: the report says why
        result = {"method": row["method"], "status": row["status"], "converged": False,
                  "message": row.get("error") or "no result was stored"}
    else:
        result = json.loads(text)
    # The worker stores the report with the result; older jobs get one here, without the static
    # comparison (which would run the solver in the API process).
    report = result.get("report") or api.trust_report(result, problem, compare_static=False)
    report["job_id"] = job_id
    with _lock:
        _cache[_key(row)] = report
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return row, report
