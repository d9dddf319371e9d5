"""`mrs submit`: send a problem file (or OpenSim files) to a running service, follow the job, fetch the result."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any, TextIO

import httpx

from . import add_method_argument
from .data import EXIT_BAD_INPUT, import_arguments
from .solve import CliInputError, collect_options, read_problem

#: Job statuses that are still moving (the service's ``queued`` and ``running``).
UNFINISHED = ("queued", "running")
#: Import fields sent as form fields with the files (the flags of the same names).
IMPORT_FIELDS = ("side", "start", "end")


def _headers(key: str | None) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"} if key else {}


def _refusal(response: httpx.Response) -> str:
    """The service's reason for a 4xx/5xx: ``<field>: <reason>`` for each 422 item, else its detail."""
    try:
        detail = response.json().get("detail")
    except ValueError:
        return f"HTTP {response.status_code}: {response.text[:500]}"
    if isinstance(detail, list):
        return "; ".join(f"{item.get('field', '?')}: {item.get('msg', '')}" for item in detail)
    return str(detail)


def _post(client: httpx.Client, args: argparse.Namespace, options: dict[str, Any]) -> httpx.Response:
    """POST /jobs with a problem file, or POST /jobs/import with the OpenSim files."""
    if args.problem:
        return client.post("/jobs", json={"problem": read_problem(args.problem), "method": args.method,
                                          "options": options})
    form: dict[str, str] = {"method": args.method, "options": json.dumps(options)}
    form.update({k: str(getattr(args, k)) for k in IMPORT_FIELDS if getattr(args, k) is not None})
    for key in ("dofs", "muscles", "emg_map"):
        if getattr(args, key):
            form[key] = ",".join(getattr(args, key))
    with ExitStack() as stack:
        files = {}
        for role in ("model", "ik", "id", "emg"):
            path = getattr(args, role)
            if path:
                try:
                    files[role] = (Path(path).name, stack.enter_context(open(path, "rb")))
                except OSError as exc:
                    raise CliInputError(f"{role}: cannot read {path!r}: {exc.strerror}") from None
        return client.post("/jobs/import", data=form, files=files)


class ProgressLine:
    """One status line, redrawn in place on a terminal (a new line per change otherwise)."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.last = ""
        self.key: tuple[Any, Any] | None = None

    def show(self, job: dict[str, Any], started: float) -> None:
        progress = job.get("progress") or {}
        text = f"{job['status']:9s} {time.monotonic() - started:6.1f} s"
        if progress.get("iteration") is not None:
            bar = "#" * min(30, int(progress["iteration"]) // 2)
            text += (f"  iteration {progress['iteration']:4d} [{bar:<30s}] objective {progress['objective']:.6g}"
                     f"  infeasibility {progress['infeasibility']:.2e}")
        if self.tty:
            self.stream.write("\r" + text.ljust(len(self.last)))
        elif (job["status"], progress.get("iteration")) != self.key:  # a log: one line per change
            self.stream.write(text + "\n")
        self.key = (job["status"], progress.get("iteration"))
        self.stream.flush()
        self.last = text

    def done(self) -> None:
        if self.tty and self.last:
            self.stream.write("\n")


def _wait(client: httpx.Client, job: dict[str, Any], timeout: float, poll: float) -> dict[str, Any]:
    """Poll the job until it finishes (or ``timeout`` s), showing progress on stderr."""
    line = ProgressLine(sys.stderr)
    started = time.monotonic()
    try:
        while job["status"] in UNFINISHED:
            line.show(job, started)
            if time.monotonic() - started > timeout:
                raise TimeoutError(f"job {job['id']} still {job['status']} after {timeout:g} s")
            time.sleep(poll)
            response = client.get(f"/jobs/{job['id']}")
            response.raise_for_status()
            job = response.json()
        line.show(job, started)
    finally:
        line.done()
    return job


def cmd_submit(args: argparse.Namespace) -> int:
    """`mrs submit`: 0 when the job succeeded (or was queued without --wait), 1 when it failed, 2 when refused."""
    if bool(args.problem) == bool(args.model):
        print("error: problem: give a problem file or --model/--ik/--id, not both", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.model and not (args.ik and args.id):
        print(f"error: {'ik' if not args.ik else 'id'}: is required with --model", file=sys.stderr)
        return EXIT_BAD_INPUT
    key = args.key or os.environ.get("MRS_API_KEY")
    wait = args.wait or args.output is not None
    try:
        with httpx.Client(base_url=args.server.rstrip("/"), headers=_headers(key), timeout=60) as client:
            response = _post(client, args, collect_options(args))
            if response.status_code != 202:
                print(f"error: {_refusal(response)}", file=sys.stderr)
                return EXIT_BAD_INPUT if response.status_code < 500 else 1
            job = response.json()
            print(f"job {job['id']} {job['status']}: {args.method} on {job['problem'].get('name') or '?'}",
                  file=sys.stderr)
            if not wait:
                print(job["id"])
                return 0
            job = _wait(client, job, args.timeout, args.poll)
            print(f"job {job['id']} {job['status']}" + (f": {job['error']}" if job.get("error") else ""),
                  file=sys.stderr)
            if args.output is not None and job.get("has_result"):
                params = {"at": "frames"} if args.at_frames else {}
                result = client.get(f"/jobs/{job['id']}/result", params=params)
                result.raise_for_status()
                text = result.text
                if args.output == "-":
                    sys.stdout.write(text + "\n")
                else:
                    Path(args.output).write_text(text + "\n", encoding="utf-8")
                    print(f"wrote {args.output}", file=sys.stderr)
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (httpx.HTTPError, TimeoutError) as exc:
        print(f"error: server: {args.server}: {exc}", file=sys.stderr)
        return 1
    return 0 if job["status"] == "succeeded" else 1


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``mrs submit`` to the ``mrs`` parser."""
    from .solve import add_option_flags

    submit = sub.add_parser("submit", help="submit a problem (or OpenSim files) to a running service")
    submit.add_argument("problem", nargs="?", help="gait-data JSON file (or give --model, --ik, --id)")
    import_arguments(submit, required=False)
    add_method_argument(submit, required=True)
    add_option_flags(submit, ())
    submit.add_argument("--server", default=os.environ.get("MRS_SERVER", "http://127.0.0.1:8000"),
                        help="service URL (default MRS_SERVER or http://127.0.0.1:8000)")
    submit.add_argument("--key", default=None, help="API key (default: the MRS_API_KEY variable)")
    submit.add_argument("--wait", action="store_true", help="follow the job until it ends (implied by -o)")
    submit.add_argument("-o", "--output", default=None, help="write the result JSON here ('-' for stdout)")
    submit.add_argument("--at-frames", action="store_true", help="the result on the problem's frames")
    submit.add_argument("--timeout", type=float, default=3600.0, help="seconds to wait (default 3600)")
    submit.add_argument("--poll", type=float, default=0.5, help="seconds between status checks (default 0.5)")
    submit.set_defaults(func=cmd_submit)
