"""A batch's results as one zip: per job its result JSON, tidy CSVs and OpenSim .sto tables, plus one tidy CSV of
every trial (``trials.csv``) and the batch's state (``batch.json``).

The zip is written to a spooled temporary file (in memory up to a few MiB, then on disk) one job at a time, so a
batch of hundreds of results never sits in memory at once, and is then streamed.
"""

from __future__ import annotations

import csv
import io
import json
import re
import tempfile
import zipfile
from typing import IO, Any, Iterator

import numpy as np

from solver import api

from ..report_cache import problem_data
from ..store.queue import Queue
from .result_formats import result_csv

#: The columns of ``trials.csv``, one row per (trial, point, muscle): ``force`` is the tendon force (N).
TRIALS_HEADER = ("trial", "time", "muscle", "excitation", "activation", "force")
_UNSAFE = re.compile(r"[^0-9A-Za-z._-]+")
_CHUNK = 1 << 16
_IN_MEMORY = 8 << 20


def folder_name(index: int, job: dict[str, Any]) -> str:
    """The job's folder in the zip: its position and its name, made safe for any file system."""
    name = _UNSAFE.sub("_", job.get("name") or (job.get("summary") or {}).get("name") or "job").strip("._")
    return f"{index + 1:03d}-{name[:80] or 'job'}"


def _trial_rows(trial: str, result: api.Result) -> Iterator[tuple[Any, ...]]:
    columns = [result.column(key) for key in ("excitations", "activations", "tendon_forces")]

    def cell(values: np.ndarray | None, t: int, m: int) -> Any:
        return "" if values is None or not np.isfinite(values[t, m]) else float(values[t, m])

    for t, when in enumerate(result.time.tolist()):
        for m, muscle in enumerate(result.muscles):
            yield (trial, when, muscle, *(cell(values, t, m) for values in columns))


def write_zip(out: IO[bytes], batch: dict[str, Any], jobs: list[dict[str, Any]], queue: Queue) -> None:
    """Write the zip of ``batch`` (its API form, ``batch["jobs"]`` the jobs' API forms) to ``out``."""
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        trials = io.StringIO()
        writer = csv.writer(trials, lineterminator="\n")
        writer.writerow(TRIALS_HEADER)
        for index, job in enumerate(jobs):
            row, text = queue.result_json(job["id"])
            if row is None or text is None:
                continue
            folder = folder_name(index, job)
            zf.writestr(f"{folder}/result.json", text)
            result = api.Result.from_dict(json.loads(text))
            zf.writestr(f"{folder}/muscles.csv", result_csv(result, "muscles"))
            zf.writestr(f"{folder}/dofs.csv", result_csv(result, "dofs"))
            data = problem_data(queue, job["id"])
            for table, columns in api.result_tables(result, data).items():
                sto = io.StringIO()
                api.write_sto(sto, result.time, columns, name=f"{result.method or 'result'} {table}")
                zf.writestr(f"{folder}/{table}.sto", sto.getvalue())
            writer.writerows(_trial_rows(folder, result))
        zf.writestr("trials.csv", trials.getvalue())
        zf.writestr("batch.json", json.dumps(batch, indent=1, default=str))


def zip_file(batch: dict[str, Any], jobs: list[dict[str, Any]], queue: Queue) -> IO[bytes]:
    """The zip in a rewound spooled temporary file (the caller closes it)."""
    out = tempfile.SpooledTemporaryFile(max_size=_IN_MEMORY)
    write_zip(out, batch, jobs, queue)
    out.seek(0)
    return out


def chunks(file: IO[bytes]) -> Iterator[bytes]:
    """The file's bytes in chunks, closing it at the end."""
    try:
        while chunk := file.read(_CHUNK):
            yield chunk
    finally:
        file.close()
