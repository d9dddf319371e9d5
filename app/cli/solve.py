"""`mrs solve` and `mrs study`: run the solver on a problem file and print a human summary."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from solver import api

from . import add_method_argument

#: CLI flag (argparse dest) -> solver option name, for the flags that map one to one.
_OPTION_FLAGS = {
    "mesh_intervals": "mesh_intervals",
    "tendon": "tendon",
    "initial_guess": "initial_guess",
    "transcription": "transcription",
    "coordinates": "coordinates",
    "cost": "cost",
    "activation_dynamics": "activation_dynamics",
    "nodes": "nodes",
    "tolerance": "tolerance",
}

EXIT_BAD_INPUT = 2


class CliInputError(Exception):
    """A problem file or flag that cannot be used; the message names the field."""


def add_solve_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of `mrs solve` (kept here so the CLI and its implementation agree)."""
    parser.add_argument("problem", help="gait-data JSON file (schema muscle-redundancy/gait-data@1)")
    add_method_argument(parser, required=True)
    parser.add_argument("--mesh-intervals", type=int, dest="mesh_intervals")
    parser.add_argument("--tendon", choices=("compliant", "rigid"))
    parser.add_argument("--initial-guess", dest="initial_guess", choices=("static", "constant", "zero"))
    parser.add_argument("--transcription", choices=("trapezoidal", "hermite-simpson"))
    parser.add_argument("--coordinates", choices=("generalized", "natural"))
    parser.add_argument("--cost", choices=("mechanical-energy", "activations-squared", "forces-squared"))
    parser.add_argument("--activation-dynamics", dest="activation_dynamics", action="store_true", default=None)
    parser.add_argument("--nodes", type=int)
    parser.add_argument("--tolerance", type=float)
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="any other solver option, value as JSON (e.g. --option reserve_weight=100)")
    parser.add_argument("-o", "--output", help="write the result JSON here ('-' for stdout)")


def add_study_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of `mrs study`."""
    parser.add_argument("problem", help="gait-data JSON file")
    add_method_argument(parser, help="one dynamic method (default: all four), or parameter-optimization")
    parser.add_argument("--mesh-intervals", type=int, dest="mesh_intervals")
    parser.add_argument("--transcription", choices=("trapezoidal", "hermite-simpson"))
    parser.add_argument("--tolerance", type=float)
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("-o", "--output", help="write the study JSON here ('-' for stdout)")


def read_problem(path: str) -> dict[str, Any]:
    """Parse a problem file; unreadable files and invalid JSON become a CliInputError."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise CliInputError(f"cannot read problem file {path!r}: {exc.strerror}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CliInputError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None


def collect_options(args: argparse.Namespace) -> dict[str, Any]:
    """Solver options from the flags that were given (unset flags keep the solver's defaults)."""
    options = {option: getattr(args, dest) for dest, option in _OPTION_FLAGS.items()
               if getattr(args, dest, None) is not None}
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
    if output is None:
        return
    text = json.dumps(payload, indent=None, separators=(",", ":"))
    if output == "-":
        stream.write(text + "\n")
    else:
        Path(output).write_text(text + "\n", encoding="utf-8")


def summarize(result: dict[str, Any]) -> str:
    """A few lines a person reads: convergence, objective, iterations, times, reserves per dof."""
    stats = result["stats"]
    lines = [
        f"method           {result['method']}",
        f"converged        {result['converged']} ({result['solver_status']})",
        f"objective        {result['objective']:.6g} {result.get('objective_unit', '')}".rstrip(),
        f"iterations       {stats.get('iterations')}",
        f"time             {stats.get('total_seconds', float('nan')):.3f} s total, "
        f"{stats.get('solve_seconds', float('nan')):.3f} s in IPOPT",
        f"size             {stats.get('n_variables')} variables, {stats.get('n_constraints')} constraints",
    ]
    if result.get("reserve_torques") is not None:
        reserves = np.asarray(result["reserve_torques"], dtype=float)
        for j, dof in enumerate(result["dofs"]):
            peak = np.max(np.abs(reserves[:, j]))
            rms = np.sqrt(np.mean(reserves[:, j] ** 2))
            lines.append(f"reserve {dof:20s} peak {peak:.3g} N*m, rms {rms:.3g} N*m")
    if stats.get("max_torque_error") is not None:
        lines.append(f"max torque error {stats['max_torque_error']:.3g} N*m")
    return "\n".join(lines)


def _summary_stream(output: str | None) -> TextIO:
    return sys.stderr if output == "-" else sys.stdout


def _checked_input(args: argparse.Namespace, method: str) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """The problem and options, validated for ``method``; None after printing why they are bad."""
    try:
        problem = read_problem(args.problem)
        options = collect_options(args)
        api.validate(problem, method, options)
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None
    except api.ProblemError as exc:
        print(f"error: {args.problem}: {exc.field}: {exc.reason}", file=sys.stderr)
        return None
    return problem, options


def run_solve(args: argparse.Namespace) -> int:
    """`mrs solve`: exit 0 when converged, 1 when the solver failed, 2 for bad input."""
    checked = _checked_input(args, args.method)
    if checked is None:
        return EXIT_BAD_INPUT
    problem, options = checked
    result = api.solve(problem, args.method, options).to_dict()
    print(summarize(result), file=_summary_stream(args.output))
    _write_json(result, args.output, sys.stdout)
    return 0 if result["converged"] else 1


def run_study(args: argparse.Namespace) -> int:
    """`mrs study`: print the comparison table and optionally write it as JSON."""
    method = args.method
    if method == "static":
        print("error: --method static: the study always includes static as its reference row", file=sys.stderr)
        return EXIT_BAD_INPUT
    checked = _checked_input(args, method or "fiber-length-implicit")
    if checked is None:
        return EXIT_BAD_INPUT
    problem, options = checked
    stream = _summary_stream(args.output)
    study = api.study(problem, method, options, report=lambda line: print(line, file=stream, flush=True))
    print(api.format_study(study), file=stream)
    _write_json(study, args.output, sys.stdout)
    return 0
