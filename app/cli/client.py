"""The client commands of a running service: `mrs submit` (a problem file or OpenSim files; follow the job,
fetch the result) and `mrs demo` (a shipped example, summarized). Both take the service and its key the same
way (:func:`add_server_arguments`) and end with one line on stderr when the service refuses or cannot be reached.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from solver.examples import EXAMPLES

from . import add_method_argument
from .data import EXIT_BAD_INPUT, import_arguments
from .solve import CliInputError, collect_options, read_problem

if TYPE_CHECKING:  # httpx loads only when a command talks to a service
    import httpx

#: Job statuses that are still moving (the service's ``queued`` and ``running``).
UNFINISHED = ("queued", "running")
#: Import fields sent as form fields with the files (the flags of the same names).
IMPORT_FIELDS = ("side", "start", "end")
#: The service when neither --server nor MRS_SERVER names one (what `mrs serve` listens on by default).
DEFAULT_SERVER = "http://127.0.0.1:8000"
#: Exit code when the service cannot be reached, failed (5xx) or the job did not succeed.
EXIT_FAILED = 1


def add_server_arguments(parser: argparse.ArgumentParser) -> None:
    """``--server`` and ``--key``, with MRS_SERVER and MRS_API_KEY as their defaults (every client command)."""
    parser.add_argument("--server", default=None, metavar="URL",
                        help=f"service URL (default: the MRS_SERVER variable, else {DEFAULT_SERVER})")
    parser.add_argument("--key", default=None, metavar="TOKEN",
                        help="API key, sent as Authorization: Bearer (default: the MRS_API_KEY variable)")


def server_url(args: argparse.Namespace) -> str:
    """The service the command talks to: --server, else MRS_SERVER, else :data:`DEFAULT_SERVER`."""
    return (args.server or os.environ.get("MRS_SERVER") or DEFAULT_SERVER).rstrip("/")


def open_client(args: argparse.Namespace, timeout: float = 60) -> httpx.Client:
    """An HTTP client for the service, sending the key (--key, else MRS_API_KEY) when there is one."""
    import httpx

    key = args.key or os.environ.get("MRS_API_KEY")
    return httpx.Client(base_url=server_url(args), headers=_headers(key), timeout=timeout)


def unreachable(exc: httpx.HTTPError) -> str:
    """Why the service did not answer, in a few words (``connection refused``, ``no answer within 60 s``)."""
    import httpx

    cause: BaseException | None = exc
    while cause is not None:
        if isinstance(cause, ConnectionRefusedError) or getattr(cause, "errno", None) == errno.ECONNREFUSED:
            return "connection refused (is mrs serve running there?)"
        cause = cause.__cause__ or cause.__context__
    if isinstance(exc, httpx.TimeoutException):
        return "no answer in time"
    if isinstance(exc, httpx.HTTPStatusError):
        return f"HTTP {exc.response.status_code}: {_refusal(exc.response)}"
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _refused(response: httpx.Response) -> int:
    """Print the service's refusal of a submission in one line; the exit code (2 for 4xx, 1 for 5xx)."""
    print(f"error: {_refusal(response)}", file=sys.stderr)
    return EXIT_BAD_INPUT if response.status_code < 500 else EXIT_FAILED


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
    if getattr(args, "us", None):
        form["us_unit"] = args.us_unit
    for key in ("dofs", "muscles", "emg_map", "us_map"):
        if getattr(args, key):
            form[key] = ",".join(getattr(args, key))
    with ExitStack() as stack:
        files = {}
        for role, flag in (("model", "model"), ("ik", "ik"), ("id", "id"), ("emg", "emg"), ("ultrasound", "us"),
                           ("grf", "grf"), ("external_loads", "external_loads")):
            path = getattr(args, flag, None)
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
    import httpx

    if bool(args.problem) == bool(args.model):
        print("error: problem: give a problem file or --model/--ik/--id, not both", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.model and not (args.ik and args.id):
        print(f"error: {'ik' if not args.ik else 'id'}: is required with --model", file=sys.stderr)
        return EXIT_BAD_INPUT
    wait = args.wait or args.output is not None
    try:
        with open_client(args) as client:
            response = _post(client, args, collect_options(args))
            if response.status_code != 202:
                return _refused(response)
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
    except TimeoutError as exc:
        print(f"error: timeout: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except httpx.HTTPError as exc:
        print(f"error: server: {server_url(args)}: {unreachable(exc)}", file=sys.stderr)
        return EXIT_FAILED
    return 0 if job["status"] == "succeeded" else EXIT_FAILED


def _demo_problem(args: argparse.Namespace) -> dict[str, Any]:
    """The example the demo posts (raises CliInputError naming the flag)."""
    parameters: dict[str, Any] = {"n_frames": args.frames} if args.frames else {}
    if args.muscles:
        parameters["muscles"] = args.muscles
    from solver.examples import example
    from solver.model.errors import ProblemError

    try:
        return example(args.example, **parameters)
    except (ProblemError, TypeError, ValueError) as exc:
        raise CliInputError(f"example: {exc}") from None


def _demo_options(text: str | None) -> dict[str, Any]:
    try:
        options = json.loads(text) if text else {}
    except json.JSONDecodeError as exc:
        raise CliInputError(f"options: is not JSON: {exc.msg}") from None
    if not isinstance(options, dict):
        raise CliInputError("options: must be a JSON object, e.g. '{\"mesh_intervals\": 50}'")
    return options


def _summary(result: dict[str, Any]) -> None:
    """The demo's printout of a result: convergence, objective, and each muscle's peaks."""
    stats = result.get("stats", {})
    print(f"converged {result['converged']} ({result['solver_status']}), objective {result['objective']:.6g} "
          f"{result.get('objective_unit', '')}".rstrip())
    print(f"iterations {stats.get('iterations')}, solve {stats.get('solve_seconds', 0):.3f} s, "
          f"max torque error {stats.get('max_torque_error', float('nan')):.2e} N*m")
    print(f"{'muscle':<22}{'peak activation':>16}{'peak force (N)':>16}")
    for m, name in enumerate(result["muscles"]):
        peak_a = max(row[m] for row in result["activations"])
        peak_f = max(row[m] for row in result["tendon_forces"])
        print(f"{name:<22}{peak_a:>16.3f}{peak_f:>16.1f}")


def cmd_demo(args: argparse.Namespace) -> int:
    """`mrs demo`: post a shipped example, wait, print a summary; exit codes as `mrs submit`'s."""
    import httpx

    try:
        problem, options = _demo_problem(args), _demo_options(args.options)
        with open_client(args, timeout=30) as client:
            response = client.post("/jobs", json={"problem": problem, "method": args.method, "options": options})
            if response.status_code != 202:
                return _refused(response)
            job = response.json()
            print(f"job {job['id']} queued: {args.method} on {problem['name']} "
                  f"({len(problem['time'])} frames, {len(problem['dofs'])} dofs, {len(problem['muscles'])} muscles)")
            job = _wait(client, job, args.timeout, 0.2)
            print(f"job {job['id']} {job['status']}" + (f": {job['error']}" if job.get("error") else ""))
            if job.get("has_result"):
                result = client.get(f"/jobs/{job['id']}/result")
                result.raise_for_status()
                _summary(result.json())
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except TimeoutError as exc:
        print(f"error: timeout: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except httpx.HTTPError as exc:
        print(f"error: server: {server_url(args)}: {unreachable(exc)}", file=sys.stderr)
        return EXIT_FAILED
    return 0 if job["status"] == "succeeded" else EXIT_FAILED


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``mrs submit`` and ``mrs demo`` to the ``mrs`` parser."""
    from .solve import add_option_flags

    submit = sub.add_parser("submit", help="submit a problem (or OpenSim files) to a running service")
    submit.add_argument("problem", nargs="?", help="gait-data JSON file (or give --model, --ik, --id)")
    import_arguments(submit, required=False)
    add_method_argument(submit, required=True)
    add_option_flags(submit, ())
    add_server_arguments(submit)
    submit.add_argument("--wait", action="store_true", help="follow the job until it ends (implied by -o)")
    submit.add_argument("-o", "--output", default=None, help="write the result JSON here ('-' for stdout)")
    submit.add_argument("--at-frames", action="store_true", help="the result on the problem's frames")
    submit.add_argument("--timeout", type=float, default=3600.0, help="seconds to wait (default 3600)")
    submit.add_argument("--poll", type=float, default=0.5, help="seconds between status checks (default 0.5)")
    submit.set_defaults(func=cmd_submit)

    demo = sub.add_parser("demo", help="post a shipped example to a running service and print the result")
    add_server_arguments(demo)
    add_method_argument(demo, default="static", help="method (default static)")
    demo.add_argument("--options", default=None, help='method options as JSON, e.g. \'{"mesh_intervals": 50}\'')
    demo.add_argument("--example", default="synthetic-leg", choices=list(EXAMPLES),
                      help="the problem (default synthetic-leg; mrs example --list)")
    demo.add_argument("--frames", type=int, default=None, help="frames of the synthesized gait data")
    demo.add_argument("--muscles", type=int, default=None, help="muscles of synthetic-2dof (1..6)")
    demo.add_argument("--timeout", type=float, default=600.0, help="seconds to wait for the job (default 600)")
    demo.set_defaults(func=cmd_demo)
