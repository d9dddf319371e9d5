"""The /ui/ pages: jobs list, submit form, one job (report, live progress, plots).

HTML for people; JSON stays the API's.
"""

from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import unquote, urlencode, urlsplit

from fastapi import APIRouter, Depends, Form, HTTPException, Query, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse
from fastapi.security import HTTPAuthorizationCredentials
from fastapi.templating import Jinja2Templates

from solver import api

from ...report_cache import cached_verdict, job_report, problem_data
from ...store.models import UNFINISHED, JobStatus
from ..auth import COOKIE_NAME, Caller, CallerDep, bearer_scheme, cookie_scheme, get_caller
from ..deps import QueueDep
from ..result_formats import sto_tables
from .plotdata import plot_data

TEMPLATES = Jinja2Templates(directory=Path(__file__).parent / "templates")
PAGE_SIZE = 25
#: The last page the jobs list asks the database for (offset 10**9, the bound of GET /jobs?offset=).
MAX_PAGE = 10**9 // PAGE_SIZE

#: What main.py includes: ``/`` and (at the end of this module) every ``/ui`` route.
router = APIRouter(include_in_schema=False)
ui = APIRouter(prefix="/ui")
LOGIN = "/ui/login"
HOME = "/ui/jobs"
#: The sign-in page's notes, by the ``reason`` a redirect to it gives (never text taken from the URL).
LOGIN_REASONS = {"refused": "Your API key is unknown or has been revoked: sign in with a valid key."}


def _utc(value: datetime | None) -> datetime | None:
    return value.replace(tzinfo=timezone.utc) if value is not None and value.tzinfo is None else value


def _duration(row: dict[str, Any]) -> str:
    """Wall time from start to finish (or to now while running), e.g. '12.3 s'."""
    start, end = _utc(row.get("started_at")), _utc(row.get("finished_at"))
    if start is None:
        return ""
    seconds = ((end or datetime.now(timezone.utc)) - start).total_seconds()
    return f"{seconds:.1f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


def _view(row: dict[str, Any]) -> dict[str, Any]:
    """A job row as the templates show it."""
    created = _utc(row["created_at"])
    return {**row, "summary": row.get("summary") or {}, "duration": _duration(row),
            "created": created.strftime("%Y-%m-%d %H:%M:%S UTC") if created else "",
            "verdict": cached_verdict(row) if row["status"] not in UNFINISHED else None,
            "unfinished": row["status"] in UNFINISHED}


def _job_or_404(queue: Any, job_id: str, scope: str | None) -> dict[str, Any]:
    row = queue.get(job_id, scope)
    if row is None:
        raise HTTPException(status_code=404, detail=f"job {job_id} not found")
    return row


def safe_next(target: str | None) -> str:
    """``target`` if it is a page of this service (a local ``/ui`` path), else the jobs list: no open redirect."""
    if not target or any(c == "\\" or c.isspace() or not c.isprintable() for c in target):
        return HOME
    parts = urlsplit(target)
    path = unquote(parts.path)  # as a browser resolves it: /ui/%2e%2e/ is /ui/../
    local = not parts.scheme and not parts.netloc and (path == "/ui" or path.startswith("/ui/"))
    if not local or "/../" in f"{path}/" or path.startswith(LOGIN):
        return HOME
    return target


def login_url(request: Request, refused: bool) -> str:
    """The sign-in page that brings the user back to this request's page (``refused``: its key was not valid)."""
    query = [("next", f"{request.url.path}?{request.url.query}" if request.url.query else request.url.path)]
    return f"{LOGIN}?{urlencode(query + ([('reason', 'refused')] if refused else []))}"


async def get_page_caller(request: Request,
                          bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
                          cookie: Annotated[str | None, Depends(cookie_scheme)]) -> Caller:
    """The caller of a page, as :func:`get_caller`; but a browser (asking for HTML) without a valid key is sent
    (303) to the sign-in page, which brings it back, instead of a JSON 401. Scripts still get the 401."""
    try:
        return await get_caller(request, bearer, cookie)
    except HTTPException as exc:
        if exc.status_code != 401 or "text/html" not in request.headers.get("accept", ""):
            raise
        raise HTTPException(status_code=303, headers={"Location": login_url(request, bool(bearer or cookie))}) from exc


#: The caller of a page a browser navigates to (the JSON and form routes under /ui keep :data:`CallerDep`).
PageCallerDep = Annotated[Caller, Depends(get_page_caller)]


@router.get("/", response_class=RedirectResponse)
def site_home() -> RedirectResponse:
    """The service's root is its pages (the API lives at its own paths, its docs at /docs)."""
    return RedirectResponse("/ui/", status_code=307)


@ui.get("", response_class=RedirectResponse)
def ui_home(request: Request) -> RedirectResponse:
    """``/ui`` is the jobs list, with the filter and page it was given (``/ui?status=failed``)."""
    query = request.url.query
    return RedirectResponse(f"{HOME}?{query}" if query else HOME, status_code=307)


@ui.get("/jobs", response_class=HTMLResponse, response_model=None)
def jobs_page(request: Request, queue: QueueDep, caller: PageCallerDep,
              status: Annotated[list[JobStatus] | None, Query()] = None,
              page: int = 1) -> HTMLResponse | RedirectResponse:
    """Jobs newest first, filtered by status, paged; refreshes itself while jobs run. A page out of range
    (a stale link, an edited URL) redirects to the nearest page that exists."""
    shown = min(max(page, 1), MAX_PAGE)  # keeps the offset within what /jobs?offset= accepts
    rows, total = queue.list(status or (), limit=PAGE_SIZE, offset=(shown - 1) * PAGE_SIZE, scope=caller.scope)
    pages = max(1, math.ceil(total / PAGE_SIZE))
    if page != min(shown, pages):
        query = urlencode([("page", min(shown, pages)), *(("status", s.value) for s in status or ())])
        return RedirectResponse(f"/ui/jobs?{query}", status_code=303)
    jobs = [_view(r) for r in rows]
    return TEMPLATES.TemplateResponse(request, "jobs.html", {
        "jobs": jobs, "total": total, "page": page, "pages": pages, "statuses": [s.value for s in JobStatus],
        "selected": [s.value for s in status or ()], "refresh": any(j["unfinished"] for j in jobs)})


@ui.get("/submit", response_class=HTMLResponse)
def submit_page(request: Request, _caller: PageCallerDep) -> HTMLResponse:
    """Upload a problem (or OpenSim files, when this service can import them), pick a method, fill its options
    (the form is built from GET /methods). Asks for a key first, as the submission will."""
    return TEMPLATES.TemplateResponse(request, "submit.html", {"methods": list(api.METHODS),
                                                               "opensim": api.opensim_available()})


TrialQuery = Annotated[int, Query(ge=0, le=99)]


@ui.get("/jobs/{job_id}", response_class=HTMLResponse)
def job_page(request: Request, job_id: str, queue: QueueDep, caller: PageCallerDep, trial: TrialQuery = 0
             ) -> HTMLResponse:
    """One job: its trust report, live progress while it runs, plots once it ends, downloads. A calibration
    job shows its parameters, fits and validation, and one trial (``?trial=i``) at a time."""
    row = _job_or_404(queue, job_id, caller.scope)
    report = calibration = None
    if row["status"] not in UNFINISHED:
        row, report = job_report(queue, job_id, caller.scope)
    if row.get("kind") == "calibration" and row.get("has_result"):
        calibration = calibration_view(json.loads(queue.result_json(job_id, caller.scope)[1] or b"{}"), trial)
    return TEMPLATES.TemplateResponse(request, "job.html", {
        "job": _view(row), "report": report, "sto_tables": sto_tables(row["method"], _optional_tables(row)),
        "dynamic": row["method"] in api.DYNAMIC_FORMULATIONS, "calibration": calibration,
        "trial_report": (report or {}).get("trials", [None] * (trial + 1))[trial] if calibration else None})


def _optional_tables(row: dict[str, Any]) -> tuple[str, ...]:
    """The metabolics and joint-load tables the job's options ask for (the page links to them)."""
    if row.get("kind") == "calibration":
        return ()
    options = row.get("options") or {}
    models = options.get("metabolics", ["bhargava2004"])
    models = [models] if isinstance(models, str) else models
    tables = tuple(f"metabolics_{m}" for m in models if m != "none")
    return tables + (("joint_loads",) if options.get("joint_loads") else ())


def calibration_view(stored: dict[str, Any], trial: int) -> dict[str, Any]:
    """What the page shows of a calibration: parameters, per-trial fits, validation, the chosen trial."""
    trials = stored.get("trials") or []
    if not 0 <= trial < len(trials):
        raise HTTPException(status_code=404, detail=f"the calibration has {len(trials)} trials; no trial {trial}")
    rows = [{"muscle": muscle, "parameter": name, **value}
            for muscle, values in (stored.get("parameters") or {}).items() for name, value in values.items()]
    return {"parameters": rows, "trials": trials, "trial": trial, "validation": stored.get("validation") or [],
            "stats": stored.get("stats") or {}, "emg_scales": stored.get("emg_scales") or {},
            "warnings": stored.get("warnings") or []}


@ui.get("/jobs/{job_id}/plots.json")
def job_plots(job_id: str, queue: QueueDep, caller: CallerDep, trial: TrialQuery = 0) -> JSONResponse:
    """The series the job page draws (muscles grouped by dof, normalized fiber states, torques, measurements);
    a calibration's ``trial`` with its calibrated muscles."""
    row, text = queue.result_json(job_id, caller.scope)
    if row is None:
        raise HTTPException(status_code=404, detail=f"job {job_id} not found")
    if text is None:
        raise HTTPException(status_code=409, detail=f"job {job_id} has no result")
    _, report = job_report(queue, job_id, caller.scope)
    stored = json.loads(text)
    if row.get("kind") != "calibration":
        result = api.Result.from_dict(stored)
        return JSONResponse(plot_data(result, problem_data(queue, job_id), (report or {}).get("id_torques")))
    results = stored.get("results") or []
    if trial >= len(results):
        raise HTTPException(status_code=404, detail=f"the calibration has {len(results)} trials; no trial {trial}")
    request = queue.problem(job_id)[1] or {}
    data = api.GaitData.from_dict(api.calibrated_problem(request["trials"][trial], stored))
    trial_report = ((report or {}).get("trials") or [{}] * len(results))[trial]
    return JSONResponse(plot_data(api.Result.from_dict(results[trial]), data, trial_report.get("id_torques")))


@ui.post("/jobs/{job_id}/cancel", response_class=RedirectResponse)
def cancel_from_page(job_id: str, queue: QueueDep, caller: CallerDep) -> RedirectResponse:
    """The job page's cancel button (a plain form: works without JavaScript)."""
    outcome, _ = queue.cancel(job_id, caller.scope)
    if outcome == "missing":
        raise HTTPException(status_code=404, detail=f"job {job_id} not found")
    return RedirectResponse(f"/ui/jobs/{job_id}", status_code=303)


@ui.post("/jobs/{job_id}/delete", response_class=RedirectResponse)
def delete_from_page(job_id: str, queue: QueueDep, caller: CallerDep) -> RedirectResponse:
    """The job page's delete button; a queued or running job is kept (cancel it first)."""
    outcome = queue.delete(job_id, caller.scope)
    if outcome == "missing":
        raise HTTPException(status_code=404, detail=f"job {job_id} not found")
    if outcome == "unfinished":
        raise HTTPException(status_code=409, detail=f"job {job_id} is not finished; cancel it first")
    return RedirectResponse("/ui/jobs", status_code=303)


@ui.get("/login", response_class=HTMLResponse)
def login_page(request: Request, next_page: Annotated[str | None, Query(alias="next")] = None,
               reason: str | None = None) -> HTMLResponse:
    """A form for the API key, kept in the ``mrs_key`` cookie (pages need it once the service has keys); after it,
    the page asked for (``next``, a local /ui path)."""
    return _login_form(request, safe_next(next_page), LOGIN_REASONS.get(reason or ""))


def _login_form(request: Request, next_page: str, error: str | None, status_code: int = 200) -> HTMLResponse:
    """The sign-in page, with the page to go to after it and why it was shown."""
    return TEMPLATES.TemplateResponse(request, "login.html", {"error": error, "next": next_page},
                                      status_code=status_code)


@ui.post("/login", response_class=HTMLResponse, response_model=None)
def login(request: Request, key: Annotated[str, Form()],
          next_page: Annotated[str | None, Form(alias="next")] = None) -> HTMLResponse | RedirectResponse:
    """Check the key, set the cookie (HTTP only, same site) and go to the page asked for (else the jobs list)."""
    if request.app.state.keys.lookup(key.strip()) is None:
        return _login_form(request, safe_next(next_page), "unknown or revoked API key", status_code=401)
    response = RedirectResponse(safe_next(next_page), status_code=303)
    response.set_cookie(COOKIE_NAME, key.strip(), httponly=True, samesite="strict")
    return response


@ui.post("/logout", response_class=RedirectResponse)
def logout() -> RedirectResponse:
    """Forget the key in this browser."""
    response = RedirectResponse("/ui/login", status_code=303)
    response.delete_cookie(COOKIE_NAME)
    return response


router.include_router(ui)  # last: it copies the /ui routes declared above
