"""`mrs example` and `mrs import`: write a problem file from the shipped examples or from OpenSim files."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from solver.examples import EXAMPLES, example
from solver.model.errors import ProblemError

from .solve import CliInputError, check_output, write_text

EXIT_BAD_INPUT = 2


def write_problem(problem: dict[str, Any], output: str) -> None:
    """The problem as JSON to a file, or to stdout for ``-``; CliInputError when the file cannot be written."""
    text = json.dumps(problem, separators=(",", ":")) + "\n"
    if output == "-":
        sys.stdout.write(text)
    else:
        write_text(output, text)


def describe(problem: dict[str, Any]) -> str:
    """One line: name, frames, dofs, muscles."""
    return (f"{problem.get('name', '')}: {len(problem['time'])} frames, {len(problem['dofs'])} dofs "
            f"({', '.join(problem['dofs'])}), {len(problem['muscles'])} muscles")


def cmd_example(args: argparse.Namespace) -> int:
    """`mrs example`: list the examples, or write one as a problem file."""
    if args.list or not args.name:
        for name, text in EXAMPLES.items():
            print(f"{name:30s} {text}")
        return 0 if args.list else EXIT_BAD_INPUT
    try:
        problem = example(args.name)
        write_problem(problem, args.output)
    except ProblemError as exc:
        print(f"error: {exc.field}: {exc.reason}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    what = describe(problem) if "trials" not in problem else (
        f"a calibration request of {len(problem['trials'])} trials ({', '.join(problem['estimate'])}); "
        f"run mrs calibrate {args.output}")
    print(f"wrote {args.output}: {what}", file=sys.stderr)
    return 0


def import_arguments(parser: argparse.ArgumentParser, required: bool = True, trials: bool = False) -> None:
    """The OpenSim inputs and the import's choices (shared by `mrs import` and `mrs submit`). With ``trials``
    the recordings of a trial (--ik, --id, --emg, --us, --grf) may be repeated, once per trial in order."""
    each = {"action": "append"} if trials else {}
    again = "; once per trial, in the order of --ik, for a batch" if trials else ""
    parser.add_argument("--model", required=required, help="OpenSim model (.osim)")
    parser.add_argument("--ik", required=required, help="inverse kinematics (.mot)" + (
        "; repeat --ik and --id once per trial for a batch of imports (one model)" if trials else ""), **each)
    parser.add_argument("--id", required=required, help=f"inverse dynamics (.sto){again}", **each)
    parser.add_argument("--side", choices=("r", "l", "both"), default=None,
                        help="hip_flexion, knee_angle, ankle_angle of the right, left or both legs (default r)")
    parser.add_argument("--dofs", nargs="+", default=None, metavar="COORDINATE", help="coordinates instead of --side")
    parser.add_argument("--start", type=float, default=None, help="first time (s) of the window")
    parser.add_argument("--end", type=float, default=None, help="last time (s) of the window")
    parser.add_argument("--muscles", nargs="+", default=None, metavar="MUSCLE",
                        help="muscles (default: every muscle with a moment arm over 0.1 mm about a chosen dof)")
    parser.add_argument("--emg", default=None, help=f"EMG envelopes (.mot/.sto), one column per channel{again}",
                        **each)
    parser.add_argument("--emg-map", nargs="+", default=[], metavar="CHANNEL=MUSCLE",
                        help="the muscle each EMG channel measures, CHANNEL=M1+M2 for several (default: columns "
                             "named as muscles)")
    parser.add_argument("--us", default=None, help=f"ultrasound fiber lengths (.mot/.sto), one column per muscle"
                                                   f"{again}", **each)
    parser.add_argument("--us-map", nargs="+", default=[], metavar="COLUMN=MUSCLE",
                        help="the muscle each fiber-length column measures (default: columns named as muscles)")
    parser.add_argument("--us-unit", choices=("m", "mm", "cm"), default="m", help="unit of the fiber lengths (m)")
    parser.add_argument("--grf", default=None, help=f"ground reaction forces (.mot) of the trial, for joint loads "
                                                    f"(option joint_loads){again}", **each)
    parser.add_argument("--external-loads", default=None, metavar="LOADS.xml",
                        help="OpenSim ExternalLoads file applying --grf to the model's bodies (with --grf)")


def import_problem(args: argparse.Namespace) -> dict[str, Any]:
    """The problem from the OpenSim files of the arguments, with its emg and ultrasound blocks; raises
    ProblemError."""
    from solver import api

    if not api.opensim_available():
        raise api.ProblemError("model", "importing OpenSim files needs the optional extra: pip install '.[opensim]'")
    api.check_map(args.emg_map, args.us_map, bool(args.emg), bool(args.us))
    try:
        side = args.side or (None if args.dofs else "r")
        problem = api.import_opensim(args.model, args.ik, args.id, dofs=args.dofs, side=side, start=args.start,
                                     end=args.end, muscles=args.muscles, name=getattr(args, "name", None))
    except api.OpenSimUnavailableError as exc:
        raise api.ProblemError("model", str(exc)) from None
    if args.emg or args.us:
        api.attach_measurements(problem, args.emg, args.emg_map, args.us, args.us_map, args.us_unit)
        api.validate(problem, "static")
    files = {"model": args.model, "ik": args.ik, "id": args.id, "grf": getattr(args, "grf", None),
             "external_loads": getattr(args, "external_loads", None)}
    problem["metadata"]["opensim_files"] = api.opensim_files(files)
    return problem


def cmd_import(args: argparse.Namespace) -> int:
    """`mrs import`: exit 0 with the problem written, 2 with ``error: <field>: <reason>``."""
    try:
        check_output(args.output)  # before the import, which takes a while
        problem = import_problem(args)
        write_problem(problem, args.output)
    except ProblemError as exc:
        print(f"error: {exc.field}: {exc.reason}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (TimeoutError, RuntimeError) as exc:
        print(f"error: import: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for warning in (problem.get("metadata") or {}).get("import_warnings", []):
        print(f"warning: {warning}", file=sys.stderr)
    print(f"wrote {args.output}: {describe(problem)}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``mrs example`` and ``mrs import`` to the ``mrs`` parser."""
    example = sub.add_parser("example", help="write a shipped example problem (mrs example --list)")
    example.add_argument("name", nargs="?", help=f"one of {', '.join(EXAMPLES)}")
    example.add_argument("--list", action="store_true", help="list the examples")
    example.add_argument("-o", "--output", default="-", help="problem file to write ('-', the default, for stdout)")
    example.set_defaults(func=cmd_example)

    imp = sub.add_parser("import", help="build a problem file from an OpenSim model, IK and ID (needs '.[opensim]')")
    import_arguments(imp)
    imp.add_argument("--name", default=None, help="the problem's name (default: the IK file's stem)")
    imp.add_argument("-o", "--output", required=True, help="problem file to write ('-' for stdout)")
    imp.set_defaults(func=cmd_import)
