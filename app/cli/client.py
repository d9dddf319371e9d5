"""The client commands of a running service, on :mod:`app.client`: `mrs submit` (a problem file, several as one
batch, or OpenSim files; follow the job or batch, fetch the results) and `mrs demo` (a shipped example,
summarized). Both take the service and its key the same way (:func:`add_server_arguments`) and end with one line
on stderr when the service refuses or cannot be reached.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, TextIO

from solver.examples import EXAMPLES

from . import add_method_argument
from .data import EXIT_BAD_INPUT, import_arguments
from .solve import CliInputError, check_output, check_output_dir, collect_options, read_problem, write_text

if TYPE_CHECKING:  # httpx and the client load only when a command talks to a service
    import httpx

    from ..client import Batch, Client, Job, Refused

#: Import fields sent as form fields with the files (the flags of the same names).
IMPORT_FIELDS = ("side", "start", "end")
#: A trial's recordings: the flag (its attribute) -> the upload's form field.
TRIAL_FILES = {"ik": "ik", "id": "id", "emg": "emg", "us": "ultrasound", "grf": "grf"}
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


def open_client(args: argparse.Namespace, timeout: float = 60) -> Client:
    """The Python client of the service, sending the key (--key, else MRS_API_KEY) when there is one."""
    from ..client import Client

    return Client(server_url(args), key=args.key or os.environ.get("MRS_API_KEY"), timeout=timeout)


def unreachable(exc: httpx.HTTPError | Refused) -> str:
    """Why the service did not answer, in a few words (``connection refused``, ``no answer within 60 s``)."""
    import httpx

    from ..client import Refused

    if isinstance(exc, Refused):
        return f"HTTP {exc.status_code}: {exc}"
    cause: BaseException | None = exc
    while cause is not None:
        if isinstance(cause, ConnectionRefusedError) or getattr(cause, "errno", None) == errno.ECONNREFUSED:
            return "connection refused (is mrs serve running there?)"
        cause = cause.__cause__ or cause.__context__
    if isinstance(exc, httpx.TimeoutException):
        return "no answer in time"
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _refused(exc: Refused) -> int:
    """Print the service's refusal of a submission in one line (a 401 with how to give the CLI a key); the exit
    code (2 for 4xx, 1 for 5xx)."""
    print(f"error: {exc}", file=sys.stderr)
    if exc.status_code == 401:
        print("hint: give the key with --key mrs_... or the MRS_API_KEY environment variable", file=sys.stderr)
    return EXIT_BAD_INPUT if exc.status_code < 500 else EXIT_FAILED


def _import_choices(args: argparse.Namespace) -> dict[str, Any]:
    """The import fields of the OpenSim flags (as POST /jobs/import takes them)."""
    choices: dict[str, Any] = {k: getattr(args, k) for k in IMPORT_FIELDS if getattr(args, k) is not None}
    if getattr(args, "us", None):
        choices["us_unit"] = args.us_unit
    for key in ("dofs", "muscles", "emg_map", "us_map"):
        if getattr(args, key):
            choices[key] = list(getattr(args, key))
    return choices


def _trials(args: argparse.Namespace) -> list[dict[str, str]]:
    """Each trial's recordings, form field -> path, from the repeated flags: one --ik and one --id per trial, and
    one --emg, --us or --grf per trial when any is given (CliInputError naming the flag otherwise)."""
    trials: list[dict[str, str]] = [{} for _ in args.ik]
    for flag, role in TRIAL_FILES.items():
        paths = getattr(args, flag, None) or []
        if paths and len(paths) != len(trials):
            raise CliInputError(f"{role}: give one --{flag} per trial ({len(trials)} --ik), got {len(paths)}")
        for trial, path in zip(trials, paths):
            trial[role] = path
    return trials


def _post(client: Client, args: argparse.Namespace, options: dict[str, Any]) -> Job:
    """Submit one problem file, or the OpenSim files of one trial for import."""
    if args.problem:
        return client.submit(read_problem(args.problem[0]), args.method, options)
    [trial] = _trials(args)
    try:
        return client.import_opensim(args.model, trial["ik"], trial["id"], args.method, options, emg=trial.get("emg"),
                                     ultrasound=trial.get("ultrasound"), grf=trial.get("grf"),
                                     external_loads=getattr(args, "external_loads", None), **_import_choices(args))
    except FileNotFoundError as exc:
        raise CliInputError(str(exc)) from None


def _post_batch(client: Client, args: argparse.Namespace, options: dict[str, Any]) -> Batch:
    """Submit the problem files, or each trial's OpenSim files with the one model, as one batch."""
    if args.problem:
        problems = [read_problem(path) for path in args.problem]
        return client.batch(problems, args.method, options, names=[Path(p).stem for p in args.problem])
    try:
        return client.import_opensim_batch(args.model, _trials(args), args.method, options,
                                           external_loads=getattr(args, "external_loads", None),
                                           **_import_choices(args))
    except FileNotFoundError as exc:
        raise CliInputError(str(exc)) from None


class ProgressLine:
    """One status line, redrawn in place on a terminal (a new line per change otherwise)."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.last = ""
        self.key: tuple[Any, ...] | None = None
        self.started = time.monotonic()

    def __call__(self, state: Job | Batch) -> None:
        from ..client import Batch

        text, key = self._batch(state) if isinstance(state, Batch) else self._job(state)
        if self.tty:
            self.stream.write("\r" + text.ljust(len(self.last)))
        elif key != self.key:  # a log: one line per change
            self.stream.write(text + "\n")
        self.key = key
        self.stream.flush()
        self.last = text
        if state.finished:
            self.done()

    def _job(self, job: Job) -> tuple[str, tuple[Any, ...]]:
        progress = job.progress or {}
        text = f"{job.status:9s} {time.monotonic() - self.started:6.1f} s"
        if progress.get("iteration") is not None:  # a bar that grows with the iterations (their total is unknown),
            # full once the job succeeded
            bar = "#" * (30 if job.status == "succeeded" else min(30, int(progress["iteration"]) // 2))
            text += (f"  iteration {progress['iteration']:4d} [{bar:<30s}] objective {progress['objective']:.6g}"
                     f"  infeasibility {progress['infeasibility']:.2e}")
        elif progress.get("phase"):  # what the solve does before its first iteration (a compile)
            text += f"  {progress['phase']}"
        return text, (job.status, progress.get("iteration"), progress.get("phase"))

    def _batch(self, batch: Batch) -> tuple[str, tuple[Any, ...]]:
        bar = "#" * int(30 * batch.progress)
        counts = ", ".join(f"{status} {n}" for status, n in batch.counts.items() if n)
        text = (f"{batch.status:9s} {time.monotonic() - self.started:6.1f} s  [{bar:<30s}] {batch.done}/{batch.total}"
                f" finished ({counts})")
        return text, (batch.status, tuple(batch.counts.values()))

    def done(self) -> None:
        if self.tty and self.last:
            self.stream.write("\n")
            self.last = ""


def _batch_progress() -> Callable[[Any], None]:
    """One bar for the whole batch: tqdm's when installed and stderr is a terminal, else a status line."""
    if sys.stderr.isatty():
        from ..client import default_progress

        bar = default_progress()
        if bar is not None:
            return bar
    return ProgressLine(sys.stderr)


def _write(text: str, output: str) -> None:
    """The result's JSON to the file ``output`` or stdout ('-'); CliInputError when the file cannot be written."""
    if output == "-":
        sys.stdout.write(text + "\n")
    else:
        write_text(output, text + "\n")
        print(f"wrote {output}", file=sys.stderr)


def _submit_one(client: Client, args: argparse.Namespace, wait: bool) -> int:
    check_output(args.output)  # before the job is posted, so that a bad path wastes no solve
    job = _post(client, args, collect_options(args))
    print(f"job {job.id} {job.status}: {args.method} on {job.problem.get('name') or '?'}", file=sys.stderr)
    if not wait:
        print(job.id)
        return 0
    job = client.wait(job, args.timeout, args.poll, progress=ProgressLine(sys.stderr))
    print(f"job {job.id} {job.status}" + (f": {job.error}" if job.error else ""), file=sys.stderr)
    if args.output is not None and job.has_result:
        _write(json.dumps(client.result_json(job, at_frames=args.at_frames), separators=(",", ":")), args.output)
    return 0 if job.status == "succeeded" else EXIT_FAILED


def _submit_batch(client: Client, args: argparse.Namespace, wait: bool) -> int:
    if args.output == "-":
        raise CliInputError("output: a batch's results are files: give a directory (-o DIR/)")
    check_output_dir(args.output, "--output")
    batch = _post_batch(client, args, collect_options(args))
    print(f"batch {batch.id} {batch.status}: {args.method} on {batch.total} {'trials' if args.model else 'problems'}",
          file=sys.stderr)
    if not wait:
        print(batch.id)
        return 0
    batch = client.wait(batch, args.timeout, args.poll, progress=_batch_progress())
    counts = ", ".join(f"{status} {n}" for status, n in batch.counts.items() if n)
    print(f"batch {batch.id} {batch.status}: {counts}", file=sys.stderr)
    for job in batch.jobs:
        if job.status != "succeeded":
            print(f"  {job.name}: {job.status}" + (f": {job.error}" if job.error else ""), file=sys.stderr)
    if args.output is not None:
        client.batch_results(batch, args.output)
        print(f"wrote {args.output} (one folder per job, trials.csv, batch.json)", file=sys.stderr)
    return 0 if batch.status == "succeeded" else EXIT_FAILED


def cmd_submit(args: argparse.Namespace) -> int:
    """`mrs submit`: 0 when the job (every job of a batch) succeeded, or was queued without --wait; 1 when one
    failed; 2 when refused. Several problem files, or several trials (--ik/--id repeated), are one batch."""
    from ..client import Refused

    if bool(args.problem) == bool(args.model):
        print("error: problem: give a problem file or --model/--ik/--id, not both", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.model and not (args.ik and args.id):
        print(f"error: {'ik' if not args.ik else 'id'}: is required with --model", file=sys.stderr)
        return EXIT_BAD_INPUT
    wait = args.wait or args.output is not None

    def submit() -> int:
        with open_client(args) as client:
            try:
                if len(args.problem) > 1 or len(args.ik or []) > 1:
                    return _submit_batch(client, args, wait)
                return _submit_one(client, args, wait)
            except Refused as exc:
                if exc.response.request.method == "POST":
                    return _refused(exc)
                raise

    return _one_line_errors(args, submit)


def _one_line_errors(args: argparse.Namespace, command: Callable[[], int]) -> int:
    """Run a client command; its bad input, a timeout or an unreachable server become one line and an exit code."""
    import httpx

    from ..client import Refused

    try:
        return command()
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except TimeoutError as exc:
        print(f"error: timeout: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (httpx.HTTPError, Refused) as exc:
        print(f"error: server: {server_url(args)}: {unreachable(exc)}", file=sys.stderr)
        return EXIT_FAILED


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
    from ..client import Refused

    def demo() -> int:
        problem, options = _demo_problem(args), _demo_options(args.options)
        with open_client(args, timeout=30) as client:
            try:
                job = client.submit(problem, args.method, options)
            except Refused as exc:
                return _refused(exc)
            print(f"job {job.id} queued: {args.method} on {problem['name']} "
                  f"({len(problem['time'])} frames, {len(problem['dofs'])} dofs, {len(problem['muscles'])} muscles)")
            job = client.wait(job, args.timeout, 0.2, progress=ProgressLine(sys.stderr))
            print(f"job {job.id} {job.status}" + (f": {job.error}" if job.error else ""))
            if job.has_result:
                _summary(client.result_json(job))
        return 0 if job.status == "succeeded" else EXIT_FAILED

    return _one_line_errors(args, demo)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``mrs submit`` and ``mrs demo`` to the ``mrs`` parser."""
    from .solve import add_option_flags

    submit = sub.add_parser("submit", help="submit a problem, several as one batch, or OpenSim files (several "
                                           "trials as one batch) to a running service")
    submit.add_argument("problem", nargs="*", help="gait-data JSON file(s): several are one batch, each job named "
                                                   "by its file's stem (or give --model, --ik, --id; --ik and --id "
                                                   "once per trial for a batch of imports, each job named by its IK "
                                                   "file's stem)")
    import_arguments(submit, required=False, trials=True)
    add_method_argument(submit, required=True)
    add_option_flags(submit, ())
    add_server_arguments(submit)
    submit.add_argument("--wait", action="store_true", help="follow the job until it ends (implied by -o)")
    submit.add_argument("-o", "--output", default=None, help="write the result JSON here ('-' for stdout); for a "
                                                             "batch, a directory for its results (one folder per "
                                                             "job with JSON, CSV and .sto files, and trials.csv)")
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
