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


def problem_data(queue: Queue, job_id: str) -> api.GaitData | None:
    """A job's problem, parsed (None when it has none, e.g. an import job that was never imported)."""
    problem = queue.problem(job_id)[1]
    if not problem:
        return None
    try:
        return api.GaitData.from_dict(problem)
    except api.ProblemError:
        return None


def _key(row: dict[str, Any]) -> tuple[str, str]:
    return row["id"], str(row.get("finished_at"))


def cached_verdict(row: dict[str, Any]) -> str | None:
    """The overall verdict of a finished job when its report was already computed (None otherwise)."""
    with _lock:
        report = _cache.get(_key(row))
    return report["verdict"] if report else None


def calibration_report(stored: dict[str, Any]) -> dict[str, Any]:
    """A calibration's report: how it ended and every trial's own report (made by the worker), worst verdict first."""
    converged = stored.get("status") == "converged"
    ending = {"name": "calibration_converged", "subject": None, "value": stored.get("solver_status"),
              "threshold": None, "verdict": "ok" if converged else "fail",
              "sentence": "The calibration converged." if converged else
              f"The calibration did not converge ({stored.get('message') or stored.get('solver_status')}): its "
              "parameters are not an optimum."}
    trials = []
    for trial, result in zip(stored.get("trials") or [], stored.get("results") or []):
        report = result.get("report") or api.trust_report(api.Result.from_dict(result), None, compare_static=False)
        trials.append({"name": trial.get("name"), **report})
    verdicts = [ending["verdict"], *(t["verdict"] for t in trials)]
    verdict = max(verdicts, key=("ok", "warn", "fail").index)
    return {"kind": "calibration", "verdict": verdict, "counts": {v: verdicts.count(v) for v in ("ok", "warn", "fail")},
            "method": stored.get("method"), "checks": [ending], "trials": trials}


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
    stored = {"method": row["method"], "status": "error", "message": row.get("error") or "no result was stored"}
    if text is not None:
        stored = json.loads(text)
    # The worker stores the report with the result; older jobs get one here, without the static
    # comparison (which would run the solver in the API process).
    if row.get("kind") == "calibration":
        report = calibration_report(stored)
    else:
        report = stored.get("report") or api.trust_report(api.Result.from_dict(stored), problem_data(queue, job_id),
                                                          compare_static=False)
    report["job_id"] = job_id
    with _lock:
        _cache[_key(row)] = report
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return row, report
