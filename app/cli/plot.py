"""`mrs plot`: a static figure of a result file (SVG, PDF or PNG) for a paper or a report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .data import EXIT_BAD_INPUT
from .solve import CliInputError, check_output, read_problem

#: The kinds and formats, repeated here so that ``mrs --help`` does not load numpy (see app.figures).
KINDS = ("activations", "forces", "emg", "fiber-lengths", "reserves", "metabolics", "joint-loads")
FORMATS = ("svg", "pdf", "png")
#: The kinds drawn from the problem's data as well as the result's: kind -> the data ``--problem`` gives.
NEEDS_PROBLEM = {"emg": "EMG"}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``mrs plot`` to the ``mrs`` parser."""
    plot = sub.add_parser("plot", help="draw a result file as a figure (SVG, PDF or PNG; needs '.[figures]')",
                          description="Draw a result (mrs solve/submit -o FILE) as small multiples, one panel per "
                                      "muscle grouped by the dof of its largest moment arm (or per dof for "
                                      "reserves). Give the problem with --problem to group the muscles, normalize "
                                      "fiber lengths and overlay gait events, EMG and ultrasound.")
    plot.add_argument("result", help="result JSON file (as written by mrs solve -o or mrs submit -o)")
    plot.add_argument("-o", "--output", required=True, help="figure file; the format is its suffix (.svg, .pdf, .png)")
    plot.add_argument("--kind", choices=KINDS, default="activations",
                      help="what to draw: activations (with excitations of a dynamic method), forces (tendon and "
                           "passive, N), emg (excitations with the scaled EMG), fiber-lengths (over lMopt, with "
                           "ultrasound), reserves (N*m, with the ID torques); default activations")
    plot.add_argument("--problem", default=None,
                      help="the problem file the result solves (for grouping, gait events, EMG, ultrasound, "
                           "fiber-length normalization and ID torques)")
    plot.add_argument("--format", choices=FORMATS, default=None, help="override the format given by the suffix")
    plot.set_defaults(func=run_plot)


def _format(args: argparse.Namespace) -> str:
    fmt = args.format or Path(args.output).suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise CliInputError(f"--output {args.output!r}: the suffix must be .svg, .pdf or .png (or give --format)")
    return fmt


def _stored_result(path: str) -> dict:
    """The result file's JSON; CliInputError when it is unreadable or not a result (a problem file, a
    calibration)."""
    stored = read_problem(path, "result file")
    if not isinstance(stored, dict) or "muscles" not in stored or "time" not in stored:
        raise CliInputError(f"{path}: not a result file (no time and muscles)")
    if stored.get("kind") == "calibration":
        raise CliInputError(f"{path}: a calibration; plot one trial's result instead")
    if "activations" not in stored and ("joint_torques" in stored or "moment_arms" in stored):
        raise CliInputError(f"{path}: a problem file, not a result file (solve it with mrs solve -o RESULT, "
                            "and give the problem with --problem)")
    return stored


def _names_differ(what: str, in_result: list[str], in_problem: list[str]) -> str | None:
    """Which of ``what`` (muscles, dofs) only the result or only the problem has; None when they are the same."""
    only_result = [n for n in in_result if n not in in_problem]
    only_problem = [n for n in in_problem if n not in in_result]
    parts = [f"{label}: {', '.join(names[:5])}{' ...' if len(names) > 5 else ''}"
             for label, names in (("only in the result", only_result), ("only in the problem", only_problem))
             if names]
    return f"{what} differ ({'; '.join(parts)})" if parts else None


def _problem_for(args: argparse.Namespace, result: Any) -> Any:
    """The typed problem of ``--problem`` (None without it); CliInputError when the kind needs one and it is
    missing, or when its muscles or dofs are not the result's (it would draw a wrong figure)."""
    from solver import api

    if args.problem is None:
        if args.kind in NEEDS_PROBLEM:
            raise CliInputError(f"--kind {args.kind}: the problem has no {NEEDS_PROBLEM[args.kind]} (no --problem "
                                f"given): this kind needs --problem PROBLEM.json")
        return None
    data = api.GaitData.from_dict(read_problem(args.problem))
    differ = [text for text in (_names_differ("muscles", list(result.muscles), [m.name for m in data.muscles]),
                                _names_differ("dofs", list(result.dofs), list(data.dofs))) if text]
    if differ:
        raise CliInputError(f"--problem {args.problem}: not the problem of {args.result}: {'; '.join(differ)}")
    return data


def run_plot(args: argparse.Namespace) -> int:
    """`mrs plot`: exit 0 with the figure written, 2 for bad input or a kind the result has no data for."""
    from solver import api

    from .. import figures

    try:
        fmt = _format(args)
        check_output(args.output)
        result = api.Result.from_dict(_stored_result(args.result))
        data = _problem_for(args, result)
        if not figures.available():
            raise CliInputError(figures.UNAVAILABLE)
        content = figures.render(result, data, args.kind, fmt)
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except api.ProblemError as exc:
        print(f"error: {args.problem}: {exc.field}: {exc.reason}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except figures.NoFigureData as exc:
        print(f"error: --kind {args.kind}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        Path(args.output).write_bytes(content)
    except OSError as exc:
        print(f"error: cannot write {args.output!r}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {args.output} ({args.kind}, {len(content) // 1024} KiB)", file=sys.stderr)
    return 0
