"""`mrs calibrate`: estimate a subject's muscle-tendon parameters over several trials (no service)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from solver.model.errors import ProblemError

from .solve import EXIT_BAD_INPUT, CliInputError, _write_json, check_output, read_problem


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``mrs calibrate`` to the ``mrs`` parser."""
    cal = sub.add_parser("calibrate", help="estimate muscle-tendon parameters over several trials (no service)",
                         description="Estimate optimal fiber lengths, tendon slack lengths and tendon stiffnesses "
                                     "of a subject from several trials at once (the request format is in the "
                                     "README, 'Calibration').")
    cal.add_argument("request", help="calibration request JSON: trials, method, estimate, couple, track, options")
    cal.add_argument("-o", "--output", help="write the calibration JSON here ('-' for stdout)")
    cal.add_argument("--validate", action="store_true",
                     help="solve every trial again without data terms, generic and calibrated, and report the fits")
    cal.add_argument("--validate-on", nargs="+", default=None, metavar="TRIAL.json",
                     help="validate on these other trials of the subject instead (a fair validation)")
    cal.add_argument("--write-osim", default=None, metavar="MODEL.osim",
                     help="write a calibrated copy of this OpenSim model (needs the opensim extra)")
    cal.add_argument("--osim-output", default=None, metavar="OUT.osim",
                     help="where --write-osim writes (default: MODEL_calibrated.osim beside the output)")
    cal.set_defaults(func=run_calibrate)


def _request(args: argparse.Namespace) -> dict[str, Any]:
    request = read_problem(args.request)
    if not isinstance(request, dict):
        raise CliInputError(f"{args.request}: a calibration request is a JSON object")
    if args.validate_on:
        request["validate"] = [read_problem(path) for path in args.validate_on]
    elif args.validate:
        request["validate"] = True
    return request


def summarize(calibration: Any) -> str:
    """The estimated parameters, each trial's fits and, when validated, the generic and calibrated fits."""
    out = calibration.to_dict()
    lines = [f"calibration      {out['status']} ({out['solver_status']}), {out['stats']['iterations']} iterations, "
             f"{out['stats']['total_seconds']:.1f} s",
             f"objective        {out['objective']:.6g}"]
    for muscle, values in out["parameters"].items():
        for name, value in values.items():
            lines.append(f"{muscle:14s} {name:22s} {value['value']:.5g} (scale {value['scale']:.4f} of "
                         f"{value['model_value']:.5g})")
    for trial in out["trials"]:
        lines.append(f"trial {trial['name']}: {_fits(trial)}")
    for check in out.get("validation") or []:
        kind = "held-out" if check["held_out"] else "calibration"
        lines.append(f"validation ({kind}) {check['name']}: generic {_fits(check['generic'])}; "
                     f"calibrated {_fits(check['calibrated'])}")
    lines += [f"warning: {w}" for w in out.get("warnings") or []]
    return "\n".join(lines)


def _fits(fits: dict[str, Any]) -> str:
    parts = []
    emg = fits.get("emg_fit") or {}
    if emg:
        parts.append(f"EMG mean r {sum(v['r'] for v in emg.values()) / len(emg):.2f}")
    for muscle, us in (fits.get("ultrasound_fit") or {}).items():
        parts.append(f"{muscle} {us['rms_mm']:.1f} mm RMS (r {us['r']:.2f})")
    return ", ".join(parts) or "no measurements"


def run_calibrate(args: argparse.Namespace) -> int:
    """`mrs calibrate`: exit 0 when converged, 1 when the solver failed, 2 for bad input."""
    from solver import api

    try:
        check_output(args.output)  # before the calibration, so that a bad path wastes none
        check_output(args.osim_output, "--osim-output")
        request = api.parse_calibration(_request(args))
        if args.write_osim and not api.opensim_available():
            raise ProblemError("write_osim", "needs the optional extra: pip install '.[opensim]'")
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ProblemError as exc:
        print(f"error: {args.request}: {exc.field}: {exc.reason}", file=sys.stderr)
        return EXIT_BAD_INPUT
    calibration = api.calibrate(request)
    stream = sys.stderr if args.output == "-" else sys.stdout
    try:  # the file first: a summary that fails must not lose the calibration
        _write_json(calibration.to_dict(), args.output, sys.stdout)
    except CliInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(summarize(calibration), file=stream)
    if args.write_osim and calibration.converged:
        return _write_model(args, calibration, stream)
    return 0 if calibration.converged else 1


def _write_model(args: argparse.Namespace, calibration: Any, stream: Any) -> int:
    from solver.io.opensim_model import write_calibrated_model

    model = Path(args.write_osim)
    beside = Path(args.output).parent if args.output not in (None, "-") else Path.cwd()
    output = Path(args.osim_output) if args.osim_output else beside / f"{model.stem}_calibrated.osim"
    try:
        written = write_calibrated_model(model, calibration.parameters(), output)
    except ProblemError as exc:
        print(f"error: {exc.field}: {exc.reason}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (TimeoutError, RuntimeError) as exc:
        print(f"error: write_osim: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"error: --osim-output {str(output)!r}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {output}: {len(written)} muscle(s) calibrated", file=stream)
    return 0
