"""`mrs solve` and `mrs study`: run the solver on a problem file and print a human summary."""

from __future__ import annotations

import argparse
import json
import math
import numbers
import os
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from solver.model.errors import ProblemError
from solver.model.limits import SCHEMA
from solver.model.settings import describe_options

from . import add_method_argument

if TYPE_CHECKING:  # the solver loads only when a command solves
    from solver.api import GaitData, MethodSettings, Result

#: Solver options with a flag of their own (``--mesh-intervals`` ...); any other: ``--option KEY=VALUE``.
SOLVE_FLAGS = ("mesh_intervals", "tendon", "initial_guess", "transcription", "coordinates", "cost",
               "activation_dynamics", "nodes", "tolerance")
STUDY_FLAGS = ("mesh_intervals", "transcription", "tolerance")

EXIT_BAD_INPUT = 2


class CliInputError(Exception):
    """A problem file or flag that cannot be used; the message names the field."""


def _merged_options() -> dict[str, dict[str, Any]]:
    """Each option as ``api.describe_options()`` describes it, over all methods: the union of the choices,
    the help text most methods share."""
    merged: dict[str, dict[str, Any]] = {}
    helps: dict[str, Counter[str]] = {}
    for options in describe_options().values():
        for name, spec in options.items():
            known = merged.setdefault(name, {**spec, "choices": []})
            known["choices"] += [c for c in spec.get("choices", ()) if c not in known["choices"]]
            helps.setdefault(name, Counter())[spec["help"]] += 1
    for name, known in merged.items():
        known["help"] = helps[name].most_common(1)[0][0]
    return merged


def add_option_flags(parser: argparse.ArgumentParser, names: tuple[str, ...]) -> None:
    """One flag per solver option in ``names``, its type, choices and help taken from the solver."""
    specs = _merged_options()
    for name in names:
        spec = specs[name]
        flag, text = "--" + name.replace("_", "-"), spec["help"].replace("%", "%%")
        if spec["kind"] == "bool":
            parser.add_argument(flag, dest=name, action="store_true", default=None, help=text)
        elif spec["kind"] == "choice":
            parser.add_argument(flag, dest=name, choices=spec["choices"], help=text)
        else:  # int, float, optional-int, optional-float
            parser.add_argument(flag, dest=name, type=int if spec["kind"].endswith("int") else float, help=text)
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="any other solver option, value as JSON (e.g. --option reserve_weight=100)")
    parser.set_defaults(option_flags=names)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``mrs solve`` and ``mrs study`` to the ``mrs`` parser."""
    solve = sub.add_parser("solve", help="solve a problem file directly (no service)")
    solve.add_argument("problem", help=f"gait-data JSON file (schema {SCHEMA})")
    add_method_argument(solve, required=True)
    add_option_flags(solve, SOLVE_FLAGS)
    solve.add_argument("-o", "--output", help="write the result JSON here ('-' for stdout)")
    solve.add_argument("--sto-dir", default=None, metavar="DIR",
                       help="also write the result as OpenSim .sto tables (activations, states, ...) in DIR")
    solve.add_argument("--at-frames", action="store_true",
                       help="resample a dynamic result from its collocation grid to the problem's frames")
    solve.add_argument("--group-processes", type=int, default=None, metavar="N",
                       help="solve up to N independent groups (both legs) at once, in forked processes; the same "
                            "result (default: the machine's cores; 1: one after the other)")
    solve.set_defaults(func=run_solve)

    study = sub.add_parser("study", help="the seed papers' comparison tables for a problem file")
    study.add_argument("problem", help="gait-data JSON file")
    add_method_argument(study, help="one dynamic method (default: all four), or parameter-optimization")
    add_option_flags(study, STUDY_FLAGS)
    study.add_argument("-o", "--output", help="write the study JSON here ('-' for stdout)")
    study.set_defaults(func=run_study)


def read_problem(path: str, what: str = "problem file") -> Any:
    """Parse a JSON input file (``what`` names it in messages); an unreadable file, one that is not UTF-8 text
    and invalid JSON become a CliInputError, so that every command reading one says why in one line."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise CliInputError(f"cannot read {what} {path!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise CliInputError(f"{path}: not a text file (UTF-8); a {what} is JSON text") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CliInputError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except RecursionError:
        raise CliInputError(f"{path}: not valid JSON (nested too deeply)") from None


def _probe(folder: Path) -> str | None:
    """Why no file can be created in the existing directory ``folder`` (None when one can): a real try, since
    permission bits do not tell (root, read-only mounts, /proc)."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            return None
    except OSError as exc:
        return exc.strerror or str(exc)


def check_output(path: str | None, flag: str = "--output") -> None:
    """Refuse (CliInputError naming ``flag`` and ``path``) an output file that cannot be written, before any
    solve starts; None and '-' (stdout) pass."""
    if path is None or path == "-":
        return
    target = Path(path)
    if target.is_dir():
        raise CliInputError(f"{flag} {path!r}: is a directory, give a file name")
    folder = target.parent
    if not folder.is_dir():
        raise CliInputError(f"{flag} {path!r}: cannot write: the directory {str(folder)!r} does not exist")
    reason = _probe(folder)
    if reason is None and target.exists():
        try:
            with target.open("a", encoding="utf-8"):  # appends nothing: only checks the file may be written
                pass
        except OSError as exc:
            reason = exc.strerror or str(exc)
    if reason is not None:
        raise CliInputError(f"{flag} {path!r}: cannot write: {reason}")


def check_output_dir(path: str | None, flag: str) -> None:
    """Refuse (CliInputError naming ``flag`` and ``path``) a directory of output files that cannot be created or
    written in, before any solve starts; None passes."""
    if path is None:
        return
    folder = Path(path)
    existing = next((p for p in (folder, *folder.parents) if p.exists()), Path("."))
    if not existing.is_dir():
        raise CliInputError(f"{flag} {path!r}: {str(existing)!r} is not a directory")
    reason = _probe(existing)
    if reason is not None:
        raise CliInputError(f"{flag} {path!r}: cannot create files in {str(existing)!r}: {reason}")


def write_text(path: str, text: str, flag: str = "--output") -> None:
    """Write ``text`` to the file ``path``; a failure becomes a CliInputError naming the flag and the path."""
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        check_output(path, flag)  # says why when it can (no such directory, a directory)
        raise CliInputError(f"{flag} {path!r}: cannot write: {exc.strerror or exc}") from None


def collect_options(args: argparse.Namespace) -> dict[str, Any]:
    """Solver options from the flags that were given (unset flags keep the solver's defaults)."""
    options = {name: getattr(args, name) for name in args.option_flags if getattr(args, name, None) is not None}
    for item in getattr(args, "option", []) or []:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise CliInputError(f"--option {item!r}: expected KEY=VALUE")
        try:
            options[key] = json.loads(raw)
        except json.JSONDecodeError:
            options[key] = raw
    return options


def _write_json(payload: dict[str, Any], output: str | None, stream: TextIO) -> None:
    """The payload as one line of JSON to ``output`` ('-': ``stream``; None: nowhere); CliInputError when the
    file cannot be written."""
    if output is None:
        return
    text = json.dumps(payload, indent=None, separators=(",", ":"))
    if output == "-":
        stream.write(text + "\n")
    else:
        write_text(output, text + "\n")


#: How many of a result's warnings the summary prints (then a count of the rest).
SUMMARY_WARNINGS = 5


def fmt(value: Any, spec: str) -> str:
    """``value`` formatted with ``spec``, or ``n/a`` when it is missing or not a finite number (a failed solve's
    objective, NaN arrays): the summary never fails on a value."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        return "n/a"
    try:
        return format(value, spec)
    except ValueError:  # a float where ``spec`` wants an int ('d')
        return format(float(value), "g")


def summarize(result: Result) -> str:
    """A few lines a person reads: convergence, objective, iterations, times, reserves per dof, warnings."""
    stats = result.stats
    lines = [
        f"method           {result.method}",
        f"converged        {result.converged} ({result.solver_status})",
        f"objective        {fmt(result.objective, '.6g')} {result.objective_unit}".rstrip(),
        f"iterations       {fmt(stats.iterations, 'd')}",
        f"time             {fmt(stats.total_seconds, '.3f')} s total, {fmt(stats.solve_seconds, '.3f')} s in IPOPT",
        f"size             {fmt(stats.n_variables, 'd')} variables, {fmt(stats.n_constraints, 'd')} constraints",
    ]
    lines += reserve_lines(result)
    if stats.max_torque_error is not None:
        lines.append(f"max torque error {fmt(stats.max_torque_error, '.3g')} N*m")
    lines += energy_lines(result.extra)
    lines += warning_lines(result.warnings)
    return "\n".join(lines)


def reserve_lines(result: Result) -> list[str]:
    """One line per dof: peak and RMS reserve torque (``n/a`` where the reserves are not finite)."""
    if result.reserve_torques is None:
        return []
    import numpy as np

    reserves = np.asarray(result.reserve_torques, dtype=float)
    lines = []
    for j, dof in enumerate(result.dofs):
        column = reserves[:, j] if reserves.ndim == 2 and j < reserves.shape[1] else np.zeros(0)
        peak = float(np.max(np.abs(column))) if column.size else None
        rms = float(np.sqrt(np.mean(column ** 2))) if column.size else None
        lines.append(f"reserve {dof:20s} peak {fmt(peak, '.3g')} N*m, rms {fmt(rms, '.3g')} N*m")
    return lines


def energy_lines(extra: dict[str, Any]) -> list[str]:
    """One line per metabolic model (mean rate, energy, per kg) and per joint load (peak in body weights)."""
    lines = []
    block = extra.get("metabolics") or {}
    for model in block.get("models") or []:
        summary = block.get(model) or {}
        line = (f"metabolics {model:13s} mean {fmt(summary.get('total_mean_rate'), '.1f')} W, "
                f"{fmt(summary.get('total_energy'), '.1f')} J over the window")
        if summary.get("mean_rate_per_kg") is not None:
            line += (f"; {fmt(summary['mean_rate_per_kg'], '.2f')} W/kg, {fmt(summary.get('energy_per_kg'), '.2f')}"
                     f" J/kg ({fmt(block.get('body_mass'), 'g')} kg)")
        lines.append(line)
    for joint, load in ((extra.get("joint_loads") or {}).get("joints") or {}).items():
        if load.get("peak_force_bw") is not None:
            lines.append(f"joint load {joint:14s} peak {fmt(load['peak_force_bw'], '.2f')} BW at "
                         f"{fmt(load.get('peak_time'), '.3f')} s")
    return lines


def warning_lines(warnings: tuple[str, ...] | list[str]) -> list[str]:
    """The result's warnings, one line each: the first :data:`SUMMARY_WARNINGS` and a count of the rest."""
    lines = [f"warning: {w}" for w in list(warnings)[:SUMMARY_WARNINGS]]
    if len(warnings) > SUMMARY_WARNINGS:
        lines.append(f"... and {len(warnings) - SUMMARY_WARNINGS} more warnings (the result's 'warnings')")
    return lines


def _summary_stream(output: str | None) -> TextIO:
    return sys.stderr if output == "-" else sys.stdout


def _checked_input(args: argparse.Namespace, method: str) -> tuple[GaitData, MethodSettings] | None:
    """The problem and settings, validated for ``method``, with the output paths checked (before any solve, so
    that a bad path wastes none); None after printing why they are bad."""
    from solver import api

    try:
        check_output(args.output)
        check_output_dir(getattr(args, "sto_dir", None), "--sto-dir")
        problem = read_problem(args.problem)
        options = collect_options(args)
        checked = api.validate(problem, method, options)
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None
    except ProblemError as exc:
        print(f"error: {args.problem}: {exc.field}: {exc.reason}", file=sys.stderr)
        return None
    return checked


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_solve(args: argparse.Namespace) -> int:
    """`mrs solve`: exit 0 when converged, 1 when the solver failed, 2 for bad input (or an output that could
    not be written)."""
    from solver import api

    checked = _checked_input(args, args.method)
    if checked is None:
        return EXIT_BAD_INPUT
    data, settings = checked
    if args.group_processes is not None and args.group_processes < 1:
        print(f"error: --group-processes {args.group_processes}: must be at least 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    with api.listening_to_phases(lambda text: print(f"{text} ...", file=sys.stderr, flush=True)):  # a compile
        result = api.solve_checked(data, settings, group_processes=args.group_processes or _cores())
    try:
        result = api.joint_loads_of(result, data, settings)
    except (ProblemError, api.OpenSimUnavailableError, TimeoutError, RuntimeError) as exc:
        print(f"warning: joint loads: {exc}", file=sys.stderr)
    try:  # the files first: a summary that fails must not lose the result
        written = _save_result(result, data, args)
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    stream = _summary_stream(args.output)
    print(summarize(result), file=stream)
    if written:
        print(written, file=stream)
    return 0 if result.converged else 1


def _save_result(result: Result, data: GaitData, args: argparse.Namespace) -> str | None:
    """Write the result to ``--output`` and ``--sto-dir`` (at the problem's frames with ``--at-frames``); the
    line saying which .sto files were written, if any. CliInputError when a path cannot be written."""
    from solver import api

    if args.output is None and args.sto_dir is None:
        return None
    if args.at_frames:
        result = api.at_frames(result, data.time)
    _write_json(result.to_dict(), args.output, sys.stdout)
    if args.sto_dir is None:
        return None
    try:
        paths = api.write_result_sto(result, args.sto_dir, data)
    except OSError as exc:
        raise CliInputError(f"--sto-dir {args.sto_dir!r}: cannot write: {exc.strerror or exc}") from None
    return f"wrote {', '.join(p.name for p in paths.values())} in {args.sto_dir}"


def run_study(args: argparse.Namespace) -> int:
    """`mrs study`: print the comparison table and optionally write it as JSON."""
    from solver import api

    method = args.method
    if method == "static":
        print("error: --method static: the study always includes static as its reference row", file=sys.stderr)
        return EXIT_BAD_INPUT
    checked = _checked_input(args, method or "fiber-length-implicit")
    if checked is None:
        return EXIT_BAD_INPUT
    data, _settings = checked
    stream = _summary_stream(args.output)
    study = api.study(data, method, collect_options(args), report=lambda line: print(line, file=stream, flush=True))
    try:  # the file first: a table that fails must not lose the study
        _write_json(study, args.output, sys.stdout)
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(api.format_study(study), file=stream)
    return 0
