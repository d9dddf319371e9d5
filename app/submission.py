"""The service's rules for a job: its time limit and its submission (validate, summarize, enqueue).

The HTTP route and any in-process caller submit through :func:`submit`; the worker takes the
effective time limit from :func:`time_limit`, so ``MRS_MAX_TIME_LIMIT`` is applied in one place.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from solver import api

from . import quota, request_checks
from .config import Settings
from .store.jsontype import JSONText
from .store.queue import NewJob, Queue

#: The priorities a job or batch may have; higher is claimed first.
PRIORITIES = range(-10, 11)


def _requested_limit(options: Mapping[str, Any]) -> float | None:
    limit = options.get("max_wall_time")
    return float(limit) if isinstance(limit, (int, float)) and not isinstance(limit, bool) else None


def time_limit(options: Mapping[str, Any], cap: float | None) -> float | None:
    """A job's time limit in seconds: its ``max_wall_time``, capped by ``cap`` (which also bounds jobs without one)."""
    limit = _requested_limit(options)
    if cap is not None:
        limit = cap if limit is None else min(limit, cap)
    return limit


def check_time_limit(options: Mapping[str, Any], cap: float | None) -> None:
    """Refuse a ``max_wall_time`` over this service's cap (``ProblemError`` on ``options.max_wall_time``)."""
    limit = _requested_limit(options)
    if cap is not None and limit is not None and limit > cap:
        raise api.ProblemError("options.max_wall_time", f"must be at most {cap:g} s on this service, got {limit:g}")


def check_size(data: api.GaitData, settings: api.MethodSettings, limit: int) -> None:
    """Refuse a job whose NLP would be larger than ``limit`` variables plus rows (``MRS_MAX_JOB_VARIABLES``)."""
    size = api.estimate_size(data, settings)
    if size > limit:
        field = "options.mesh_intervals" if hasattr(settings, "mesh_intervals") else "problem"
        raise api.ProblemError(field, f"makes a problem of about {size:,} NLP variables and constraint rows "
                                      f"({data.n_muscles} muscles, {data.n_dofs} dofs, {settings.method}); the "
                                      f"limit of this service is {limit:,} (MRS_MAX_JOB_VARIABLES)")


def problem_summary(data: api.GaitData) -> dict[str, Any]:
    """What a job listing shows of its problem (without loading the problem)."""
    return {"name": data.name, "frames": data.n_frames, "dofs": data.n_dofs, "muscles": data.n_muscles}


def check_priority(priority: int, admin: bool, field: str = "priority") -> None:
    """Refuse a priority outside -10..10, or above 0 from a key that is not an admin's (so no key can push its
    jobs ahead of everyone else's; any key may lower its own, e.g. a background batch)."""
    if priority not in PRIORITIES:
        raise api.ProblemError(field, f"must be an integer from {PRIORITIES[0]} to {PRIORITIES[-1]}, got {priority}")
    if priority > 0 and not admin:
        raise api.ProblemError(field, f"above 0 needs an admin key (got {priority}); a key may lower the priority "
                                      "of its own jobs")


def checked_job(settings: Settings, problem: dict[str, Any], method: str, options: Mapping[str, Any] | None = None,
                max_attempts: int | None = None, name: str | None = None) -> NewJob:
    """Validate a solve request into the job to queue (its normalized settings, summary and size). Raises
    ``api.ProblemError``."""
    options = dict(options or {})
    request_checks.check_problem(problem)
    request_checks.check_value(options, "options")
    check_time_limit(options, settings.max_time_limit)
    data, checked = api.validate(problem, method, options)
    if getattr(checked, "joint_loads", ()):
        raise api.ProblemError("options.joint_loads", "needs the OpenSim files on the service: submit them with "
                                                      "POST /jobs/import (mrs submit --model ... --grf ... "
                                                      "--external-loads ...), not a problem file")
    check_size(data, checked, settings.max_job_variables)
    summary = problem_summary(data)
    text = JSONText.of(problem)  # stored as it is: serialized once for its size and the row
    return NewJob(text, method, checked.to_dict(), summary, max_attempts or settings.max_attempts,
                  stored_bytes=len(text), name=name)


def submit(queue: Queue, settings: Settings, problem: dict[str, Any], method: str,
           options: Mapping[str, Any] | None = None, max_attempts: int | None = None,
           owner: str | None = None, priority: int = 0, admin: bool = True) -> dict[str, Any]:
    """Validate a solve request and queue it for ``owner`` (an API key id) with its normalized settings; returns
    the job row. Raises ``api.ProblemError`` before queueing."""
    check_priority(priority, admin)
    job = checked_job(settings, problem, method, options, max_attempts)
    if owner is not None:
        quota.check(queue, settings, owner, job.stored_bytes)
    return queue.enqueue(job.problem, job.method, job.options, job.summary, max_attempts=job.max_attempts,
                         owner=owner, stored_bytes=job.stored_bytes, priority=priority)


def check_batch(settings: Settings, size: int, priority: int = 0, name: str | None = None, admin: bool = True,
                field: str = "jobs") -> None:
    """Refuse a batch's own fields before its jobs are checked: its priority, its name, and a size outside
    1..``MRS_MAX_BATCH_JOBS`` (``api.ProblemError`` on ``field``, the request's list of jobs or trials)."""
    check_priority(priority, admin)
    if name is not None:
        request_checks.check_text(name, "name", name=True)
    if not 1 <= size <= settings.max_batch_jobs:
        raise api.ProblemError(field, f"must hold 1 to {settings.max_batch_jobs} {field} (MRS_MAX_BATCH_JOBS), "
                                      f"got {size}")


def enqueue_batch(queue: Queue, settings: Settings, checked: list[NewJob], owner: str | None = None,
                  priority: int = 0, name: str | None = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Queue a batch's validated jobs at once. The quotas count jobs: the key must be under its active-job cap
    when it submits, and the batch may then take it past the cap (its jobs wait their turns in the queue); the
    storage quota counts every job's bytes."""
    if owner is not None:
        quota.check(queue, settings, owner, sum(job.stored_bytes for job in checked), jobs=len(checked))
    return queue.enqueue_batch(checked, owner=owner, priority=priority, name=name)


def submit_batch(queue: Queue, settings: Settings, jobs: list[dict[str, Any]], owner: str | None = None,
                 priority: int = 0, name: str | None = None, admin: bool = True
                 ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Validate every job of a batch (each ``{problem, method, options, name}``), then queue them all at once.

    Nothing is queued when any job is refused (``api.ProblemError`` on ``jobs[i].<field>``, fields of the request
    body). Quotas as :func:`enqueue_batch`."""
    check_batch(settings, len(jobs), priority, name, admin)
    checked = []
    for i, job in enumerate(jobs):
        if job.get("name") is not None:
            request_checks.check_text(job["name"], f"jobs[{i}].name", name=True)
        try:
            checked.append(checked_job(settings, job["problem"], job["method"], job.get("options"),
                                       job.get("max_attempts"), job.get("name") or job["problem"].get("name")))
        except api.ProblemError as exc:
            field = exc.field if exc.field in ("method", "problem", "options") or exc.field.startswith(
                "options.") else f"problem.{exc.field}"
            raise api.ProblemError(f"jobs[{i}].{field}", exc.reason) from None
    return enqueue_batch(queue, settings, checked, owner, priority, name)


def submit_calibration(queue: Queue, settings: Settings, request: dict[str, Any], max_attempts: int | None = None,
                       owner: str | None = None) -> dict[str, Any]:
    """Validate a calibration request and queue it as a job of kind ``calibration`` (the request is its problem).

    Raises ``api.ProblemError`` (``trials[i].<field>`` inside a trial) before queueing."""
    if not isinstance(request, dict):
        raise api.ProblemError("request", "must be a JSON object with trials, method and estimate")
    for key in ("trials", "validate"):
        trials = request.get(key)
        for i, trial in enumerate(trials if isinstance(trials, list) else []):
            try:
                request_checks.check_problem(trial)
            except api.ProblemError as exc:
                raise api.ProblemError(f"{key}[{i}].{exc.field}", exc.reason) from None
    request_checks.check_value({k: v for k, v in request.items() if k not in ("trials", "validate")}, "")
    check_time_limit(request.get("options") or {}, settings.max_time_limit)
    checked = api.parse_calibration(request)
    size = sum(api.estimate_size(trial, checked.settings) for trial in checked.trials)
    size = max([size, *(api.estimate_size(trial, checked.settings) for trial in checked.validation_trials)])
    if size > settings.max_job_variables:
        raise api.ProblemError("trials", f"make a problem of about {size:,} NLP variables and constraint rows; the "
                                         f"limit of this service is {settings.max_job_variables:,} "
                                         "(MRS_MAX_JOB_VARIABLES)")
    stored = len(json.dumps(request))
    if owner is not None:
        quota.check(queue, settings, owner, stored)
    summary = {"name": checked.name or checked.trial_names[0], "frames": sum(t.n_frames for t in checked.trials),
               "dofs": max(t.n_dofs for t in checked.trials), "muscles": len(checked.muscle_names),
               "trials": len(checked.trials)}
    return queue.enqueue(request, checked.method, checked.settings.to_dict(), summary,
                         max_attempts=max_attempts or settings.max_attempts, owner=owner, stored_bytes=stored,
                         kind="calibration")


def checked_import(settings: Settings, files: Mapping[str, tuple[str, str]], choices: Mapping[str, Any],
                   method: str, options: Mapping[str, Any] | None = None, max_attempts: int | None = None,
                   name: str | None = None) -> NewJob:
    """Validate an import request into the job to queue: the OpenSim files (role -> (file name, text)) and choices
    are stored for a worker to import, then solve. The method and options are checked now; the problem is ``{}``
    until imported. ``name`` is the job's name in a batch. Raises ``api.ProblemError``."""
    options = dict(options or {})
    request_checks.check_value(options, "options")
    check_time_limit(options, settings.max_time_limit)
    checked = api.settings_for(method, options)
    api.check_map(choices.get("emg_map") or [], choices.get("us_map") or [], bool(files.get("emg")),
                  bool(files.get("ultrasound")))
    uploads = {"files": {role: text for role, (_name, text) in files.items()},
               "names": {role: name for role, (name, _text) in files.items()},
               "choices": {k: v for k, v in choices.items() if v is not None}}
    summary = {"name": choices.get("name") or Path(files["ik"][0]).stem, "frames": 0, "dofs": 0, "muscles": 0}
    stored = sum(len(text) for text in uploads["files"].values())
    return NewJob({}, method, checked.to_dict(), summary, max_attempts or settings.max_attempts, uploads=uploads,
                  stored_bytes=stored, name=name)


def submit_import(queue: Queue, settings: Settings, files: Mapping[str, tuple[str, str]],
                  choices: Mapping[str, Any], method: str, options: Mapping[str, Any] | None = None,
                  max_attempts: int | None = None, owner: str | None = None) -> dict[str, Any]:
    """Validate an import request (:func:`checked_import`) and queue it for ``owner``; returns the job row."""
    job = checked_import(settings, files, choices, method, options, max_attempts)
    if owner is not None:
        quota.check(queue, settings, owner, job.stored_bytes)
    return queue.enqueue(job.problem, job.method, job.options, job.summary, max_attempts=job.max_attempts,
                         uploads=job.uploads, owner=owner, stored_bytes=job.stored_bytes)
