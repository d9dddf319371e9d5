"""A Python client of a running service, for scripts and notebooks: submit problems (one, a batch, or OpenSim
files), wait with a progress display, and get results as typed objects with numpy arrays.

    from app.client import Client
    client = Client("http://127.0.0.1:8000")            # or MRS_SERVER / MRS_API_KEY from the environment
    job = client.wait(client.submit(problem, "static"))
    result = client.result(job)                          # result.activations: numpy [points, muscles]
    result.to_dataframe()                                # tidy, when pandas is installed

It is synchronous (httpx). A refusal (any 4xx/5xx) raises :class:`Refused` with the service's reason in one line;
a service that cannot be reached raises ``httpx.HTTPError``. ``mrs submit`` and ``mrs demo`` use it.
"""

from __future__ import annotations

import io
import json
import os
import time
import zipfile
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence, TypeVar, Union

import httpx
import numpy as np
import orjson

#: The service when neither the ``server`` argument nor MRS_SERVER names one (what `mrs serve` listens on).
DEFAULT_SERVER = "http://127.0.0.1:8000"
#: Job (and batch) statuses that are still moving.
UNFINISHED = ("queued", "running")
#: The longest long poll asked of the service (its limit for GET /jobs/{id}?wait=).
LONG_POLL_SECONDS = 30.0
#: The per-point columns of a result, each [points, muscles] or [points, dofs] (see ``solver.result``).
MUSCLE_COLUMNS = ("excitations", "activations", "tendon_forces", "fiber_lengths", "fiber_velocities",
                  "passive_forces")
DOF_COLUMNS = ("reserve_torques", "muscle_torques")


class Refused(Exception):
    """The service answered 4xx or 5xx; ``str()`` is its reason in one line (``<field>: <reason>`` for a 422)."""

    def __init__(self, response: httpx.Response) -> None:
        self.response = response
        self.status_code = response.status_code
        self.detail = _detail(response)
        super().__init__(_reason(self.detail, response))


def _detail(response: httpx.Response) -> Any:
    try:
        return response.json().get("detail")
    except (ValueError, AttributeError):
        return None


def _reason(detail: Any, response: httpx.Response) -> str:
    if isinstance(detail, list):
        return "; ".join(f"{item.get('field', '?')}: {item.get('msg', '')}" for item in detail)
    if detail is not None:
        return str(detail)
    return f"HTTP {response.status_code}: {response.text[:500]}"


@dataclass(frozen=True)
class Job:
    """A job as the service reports it (``raw`` is the whole answer)."""

    id: str
    status: str
    method: str
    name: str | None
    batch_id: str | None
    has_result: bool
    error: str | None
    progress: dict[str, Any] | None
    problem: dict[str, Any]
    raw: dict[str, Any] = field(repr=False)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> "Job":
        return cls(id=data["id"], status=data["status"], method=data["method"], name=data.get("name"),
                   batch_id=data.get("batch_id"), has_result=bool(data.get("has_result")), error=data.get("error"),
                   progress=data.get("progress"), problem=dict(data.get("problem") or {}), raw=dict(data))

    @property
    def finished(self) -> bool:
        return self.status not in UNFINISHED


@dataclass(frozen=True)
class Batch:
    """A batch as the service reports it: status, jobs per status, the share finished (0 to 1), its jobs."""

    id: str
    name: str | None
    status: str
    counts: dict[str, int]
    total: int
    progress: float
    jobs: list[Job]
    raw: dict[str, Any] = field(repr=False)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> "Batch":
        return cls(id=data["id"], name=data.get("name"), status=data["status"], counts=dict(data["counts"]),
                   total=int(data["total"]), progress=float(data["progress"]),
                   jobs=[Job.from_json(job) for job in data["jobs"]], raw=dict(data))

    @property
    def finished(self) -> bool:
        return self.status not in UNFINISHED

    @property
    def done(self) -> int:
        """Jobs finished (succeeded, failed or cancelled)."""
        return self.total - self.counts.get("queued", 0) - self.counts.get("running", 0)


def _array(value: Any) -> np.ndarray | None:
    return None if value is None else np.array(value, dtype=float)  # JSON nulls (gaps) become nan


@dataclass(frozen=True)
class Result:
    """A solve's result with numpy arrays: ``time`` [points] s, muscle columns [points, muscles], dof columns
    [points, dofs]; a column the method does not have is None. ``raw`` is the result JSON (stats, report, ...)."""

    job_id: str
    method: str
    status: str
    converged: bool
    objective: float | None
    time: np.ndarray
    muscles: list[str]
    dofs: list[str]
    excitations: np.ndarray | None
    activations: np.ndarray | None
    tendon_forces: np.ndarray | None
    fiber_lengths: np.ndarray | None
    fiber_velocities: np.ndarray | None
    passive_forces: np.ndarray | None
    reserve_torques: np.ndarray | None
    muscle_torques: np.ndarray | None
    stats: dict[str, Any]
    raw: dict[str, Any] = field(repr=False)

    @classmethod
    def from_json(cls, job_id: str, data: Mapping[str, Any]) -> "Result":
        columns = {key: _array(data.get(key)) for key in (*MUSCLE_COLUMNS, *DOF_COLUMNS)}
        return cls(job_id=job_id, method=data.get("method", ""), status=data.get("status", ""),
                   converged=bool(data.get("converged")), objective=data.get("objective"),
                   time=np.array(data.get("time") or [], dtype=float), muscles=list(data.get("muscles") or []),
                   dofs=list(data.get("dofs") or []), stats=dict(data.get("stats") or {}), raw=dict(data),
                   **columns)

    def to_dataframe(self, over: str = "muscles") -> Any:
        """A tidy pandas DataFrame: one row per (time, muscle) with the muscle columns, or per (time, dof) with
        ``over="dofs"``. Needs pandas (``pip install pandas``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_dataframe needs pandas: pip install pandas") from None
        names, keys = (self.dofs, DOF_COLUMNS) if over == "dofs" else (self.muscles, MUSCLE_COLUMNS)
        n_points, n_names = len(self.time), len(names)
        frame = {"time": np.repeat(self.time, n_names), over[:-1]: np.tile(np.array(names, dtype=object), n_points)}
        for key in keys:
            values = getattr(self, key)
            if values is not None:
                frame[key] = values.reshape(-1)
        return pd.DataFrame(frame)


Progress = Callable[[Union[Job, Batch]], None]
Waited = TypeVar("Waited", Job, Batch)


def _without_monitor(bar: type) -> type:
    """The tqdm class without its monitor thread: the bar is updated at every poll anyway, and a thread left
    running would keep a local solve in the same process from forking its groups (see solver.numerics)."""
    return type(bar.__name__, (bar,), {"monitor_interval": 0})


class _TqdmProgress:
    """A tqdm bar: jobs finished of a batch, or a job's IPOPT iterations (when tqdm is installed)."""

    def __init__(self) -> None:
        from tqdm.auto import tqdm

        self._tqdm = _without_monitor(tqdm)
        self.bar: Any = None

    def __call__(self, state: Job | Batch) -> None:
        if self.bar is None:
            total = state.total if isinstance(state, Batch) else None
            what = dict(total=total, desc=f"{'batch' if isinstance(state, Batch) else 'job'} {state.id[:8]}",
                        unit="job" if total else "it")
            try:
                self.bar = self._tqdm(**what)
            except ImportError:  # a notebook without ipywidgets: the text bar
                from tqdm import tqdm

                self.bar = _without_monitor(tqdm)(**what)
        done = state.done if isinstance(state, Batch) else int((state.progress or {}).get("iteration") or 0)
        self.bar.update(max(0, done - self.bar.n))
        self.bar.set_postfix_str(state.status, refresh=True)
        if state.finished:
            self.bar.close()


def default_progress() -> Progress | None:
    """A tqdm bar for :meth:`Client.wait` (a new one per wait), or None when tqdm is not installed."""
    try:
        return _TqdmProgress()
    except ImportError:
        return None


class Client:
    """The service at ``server`` (default MRS_SERVER, else :data:`DEFAULT_SERVER`) with the API key ``key``
    (default MRS_API_KEY; none for an open service). Use it as a context manager, or call :meth:`close`."""

    def __init__(self, server: str | None = None, key: str | None = None, timeout: float = 60.0,
                 transport: httpx.BaseTransport | None = None) -> None:
        self.server = (server or os.environ.get("MRS_SERVER") or DEFAULT_SERVER).rstrip("/")
        key = key or os.environ.get("MRS_API_KEY")
        self.http = httpx.Client(base_url=self.server, timeout=timeout, transport=transport,
                                 headers={"Authorization": f"Bearer {key}"} if key else {})

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.http.close()

    def _call(self, method: str, path: str, expect: Iterable[int] = (200,), **kwargs: Any) -> httpx.Response:
        response = self.http.request(method, path, **kwargs)
        if response.status_code not in tuple(expect):
            raise Refused(response)
        return response

    # --- submitting ------------------------------------------------------------------------------------------------

    def submit(self, problem: Mapping[str, Any] | str | Path, method: str = "static",
               options: Mapping[str, Any] | None = None, priority: int = 0,
               max_attempts: int | None = None) -> Job:
        """Queue one solve of ``problem`` (gait data, or the path of its JSON file)."""
        body: dict[str, Any] = {"problem": _problem(problem), "method": method, "options": dict(options or {})}
        if priority:
            body["priority"] = priority
        if max_attempts is not None:
            body["max_attempts"] = max_attempts
        return Job.from_json(self._call("POST", "/jobs", (202,), json=body).json())

    def batch(self, problems: Sequence[Mapping[str, Any] | str | Path], method: str = "static",
              options: Mapping[str, Any] | None = None, names: Sequence[str | None] | None = None,
              name: str | None = None, priority: int = 0) -> Batch:
        """Queue one job per problem (dicts or JSON file paths) as one batch; all are validated before any is
        queued. A problem may also be ``{"problem": ..., "method": ..., "options": ..., "name": ...}`` to give
        that job its own method and options. ``names`` name the trials (default: a file's stem, else the
        problem's name)."""
        jobs = []
        for i, item in enumerate(problems):
            if isinstance(item, Mapping) and "problem" in item:
                job = {"method": method, "options": dict(options or {}), **item, "problem": _problem(item["problem"])}
            else:
                job = {"problem": _problem(item), "method": method, "options": dict(options or {})}
                if isinstance(item, (str, Path)):
                    job["name"] = Path(item).stem
            if names is not None and names[i] is not None:
                job["name"] = names[i]
            jobs.append(job)
        body: dict[str, Any] = {"jobs": jobs, "priority": priority}
        if name is not None:
            body["name"] = name
        return Batch.from_json(self._call("POST", "/batches", (202,), json=body).json())

    def import_opensim(self, model: str | Path, ik: str | Path, id: str | Path, method: str = "static",
                       options: Mapping[str, Any] | None = None, emg: str | Path | None = None,
                       ultrasound: str | Path | None = None, grf: str | Path | None = None,
                       external_loads: str | Path | None = None, **choices: Any) -> Job:
        """Upload OpenSim files (model, IK, ID; optional EMG, ultrasound, and ground reactions with the
        ExternalLoads file that applies them, for joint loads) for a worker to import and solve.

        ``choices`` are the import's fields: ``side``, ``dofs``, ``muscles``, ``emg_map``, ``us_map`` (lists or
        comma-separated text), ``start``, ``end``, ``name``, ``us_unit``, ``max_attempts``."""
        form = {key: _form_text(value) for key, value in
                {"method": method, "options": dict(options or {}), **choices}.items() if value is not None}
        paths = {"model": model, "ik": ik, "id": id, "emg": emg, "ultrasound": ultrasound, "grf": grf,
                 "external_loads": external_loads}
        with ExitStack() as stack:
            files = _open_files(stack, {role: path for role, path in paths.items() if path is not None})
            return Job.from_json(self._call("POST", "/jobs/import", (202,), data=form, files=files).json())

    def import_opensim_batch(self, model: str | Path | None, trials: Sequence[Mapping[str, Any] | Sequence[Any]],
                             method: str = "static", options: Mapping[str, Any] | None = None,
                             name: str | None = None, priority: int = 0, **choices: Any) -> Batch:
        """Upload the OpenSim files of several trials in one request: one import job per trial, one batch (every
        trial is checked before any is queued). The model is sent once.

        ``trials``: per trial an ``(ik, id)`` pair, or a mapping with its files ``ik``, ``id`` (optional ``emg``,
        ``ultrasound``, ``grf``, ``model``) and any field of its own (``name``, ``start``, ``end``, ``method``,
        ``options``, ``side``, ...). ``method``, ``options`` and ``choices`` (:meth:`import_opensim`'s, and
        ``external_loads``) are every trial's unless the trial gives its own; ``name`` names the batch."""
        form = {key: _form_text(value) for key, value in
                {"method": method, "options": dict(options or {}), "name": name, "priority": priority or None,
                 **{k: v for k, v in choices.items() if k not in _FILE_ROLES}}.items() if value is not None}
        paths = {role: choices[role] for role in _FILE_ROLES if choices.get(role) is not None}
        if model is not None:
            paths["model"] = model
        for i, trial in enumerate(trials):
            fields = dict(trial) if isinstance(trial, Mapping) else dict(zip(("ik", "id"), trial))
            for key, value in fields.items():
                if value is None:
                    continue
                if key in _FILE_ROLES:
                    paths[f"trials[{i}].{key}"] = value
                else:
                    form[f"trials[{i}].{key}"] = _form_text(value)
        with ExitStack() as stack:
            files = _open_files(stack, paths)
            return Batch.from_json(self._call("POST", "/batches/import", (202,), data=form, files=files).json())

    # --- following -------------------------------------------------------------------------------------------------

    def job(self, job: Job | str) -> Job:
        """The job's current state."""
        return Job.from_json(self._call("GET", f"/jobs/{_id(job)}").json())

    def get_batch(self, batch: Batch | str) -> Batch:
        """The batch's current state."""
        return Batch.from_json(self._call("GET", f"/batches/{_id(batch)}").json())

    def wait(self, what: Waited, timeout: float = 3600.0, poll: float = 0.5,
             progress: Progress | bool | None = True) -> Waited:
        """Poll a job or a batch every ``poll`` seconds until it finishes; returns its final state
        (``TimeoutError`` after ``timeout`` s). A job is long-polled (``GET /jobs/{id}?wait=``): its end is seen
        within the service's tick (10 ms), not at the next poll.

        ``progress``: a callable given each state as it is polled, True for a tqdm bar when tqdm is installed,
        or None/False for nothing."""
        show = default_progress() if progress is True else (progress or None)
        started = time.monotonic()
        state = what
        while True:
            if show is not None:
                show(state)
            if state.finished:
                return state
            if time.monotonic() - started > timeout:
                kind = "batch" if isinstance(state, Batch) else "job"
                raise TimeoutError(f"{kind} {state.id} still {state.status} after {timeout:g} s")
            asked = time.monotonic()
            if isinstance(state, Batch):
                time.sleep(poll)
                state = self.get_batch(state)
                continue
            state = self._job_waiting(state, min(poll, LONG_POLL_SECONDS, max(timeout - (asked - started), 0.0)))
            if not state.finished:  # a service without long polling answers at once
                time.sleep(max(0.0, poll - (time.monotonic() - asked)))

    def _job_waiting(self, job: Job, seconds: float) -> Job:
        """The job's state once it has finished, or after ``seconds`` (the service's long poll)."""
        return Job.from_json(self._call("GET", f"/jobs/{_id(job)}", params={"wait": round(seconds, 3)}).json())

    # --- results ---------------------------------------------------------------------------------------------------

    def result_json(self, job: Job | str, at_frames: bool = False, trial: int | None = None) -> dict[str, Any]:
        """The result object as the service stores it (``at_frames``: resampled at the problem's frames; ``trial``:
        one trial's solution of a calibration job, whose result is otherwise the whole calibration)."""
        params: dict[str, Any] = {"at": "frames"} if at_frames else {}
        if trial is not None:
            params["trial"] = trial
        return orjson.loads(self._call("GET", f"/jobs/{_id(job)}/result", params=params).content)  # 6x json's speed

    def result(self, job: Job | str, at_frames: bool = False, trial: int | None = None) -> Result:
        """The job's solution as a :class:`Result` (numpy arrays; ``to_dataframe()``); for a calibration job give
        ``trial`` (its estimated parameters are in :meth:`result_json`)."""
        data = self.result_json(job, at_frames, trial)
        if data.get("kind") == "calibration":
            raise ValueError(f"job {_id(job)} is a calibration: give trial=0..{len(data.get('results') or []) - 1} "
                             "for one trial's solution, or use result_json() for the calibration")
        return Result.from_json(_id(job), data)

    def batch_results(self, batch: Batch | str, directory: str | Path | None = None) -> zipfile.ZipFile:
        """The zip of every result of a finished batch (per job result.json, CSVs and .sto tables; trials.csv of
        all trials); extracted into ``directory`` when given. Returns the open zip."""
        response = self._call("GET", f"/batches/{_id(batch)}/results")
        archive = zipfile.ZipFile(io.BytesIO(response.content))
        if directory is not None:
            Path(directory).mkdir(parents=True, exist_ok=True)
            archive.extractall(directory)
        return archive

    # --- stopping and cleaning up ---------------------------------------------------------------------------------

    def cancel(self, what: Job | Batch | str) -> Job | Batch:
        """Cancel a job (a job id as text) or every unfinished job of a :class:`Batch`."""
        if isinstance(what, Batch):
            return Batch.from_json(self._call("DELETE", f"/batches/{what.id}").json())
        return Job.from_json(self._call("POST", f"/jobs/{_id(what)}/cancel").json())

    def delete(self, job: Job | str) -> None:
        """Remove a finished job and its result."""
        self._call("DELETE", f"/jobs/{_id(job)}", (204,))


#: The form fields of POST /jobs/import (and of a trial of POST /batches/import) that are files.
_FILE_ROLES = ("model", "ik", "id", "emg", "ultrasound", "grf", "external_loads")


def _form_text(value: Any) -> str:
    """A form field's text: JSON for an object (options), comma-separated for a list (dofs, maps)."""
    if isinstance(value, Mapping):
        return json.dumps(dict(value))
    return ",".join(value) if isinstance(value, (list, tuple)) else str(value)


def _open_files(stack: ExitStack, paths: Mapping[str, str | Path]) -> list[tuple[str, tuple[str, Any]]]:
    """The files to upload, form field -> path, opened in ``stack``; FileNotFoundError names the field."""
    files = []
    for field_name, path in paths.items():
        try:
            files.append((field_name, (Path(path).name, stack.enter_context(open(path, "rb")))))
        except OSError as exc:
            raise FileNotFoundError(f"{field_name}: cannot read {str(path)!r}: {exc.strerror}") from None
    return files


def _id(what: Job | Batch | str) -> str:
    return what if isinstance(what, str) else what.id


def _problem(problem: Mapping[str, Any] | str | Path) -> dict[str, Any]:
    if isinstance(problem, (str, Path)):
        return json.loads(Path(problem).read_text(encoding="utf-8"))
    return dict(problem)
