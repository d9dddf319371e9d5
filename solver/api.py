"""The solver's one door: ``validate``, ``solve``, ``trust_report``, ``study``, the examples, the limits and the
OpenSim files in and out.

The app imports nothing else of ``solver``. ``validate`` checks a request once into a typed
:class:`GaitData` and the typed settings of its method; ``solve_checked`` solves those, ``solve``
does both. A solve returns a frozen :class:`Result` whose ``status`` is a :class:`SolveStatus`; call
``Result.to_dict()`` and ``Result.from_dict()`` at the edges (HTTP, CLI, storage). A solve that does
not converge is returned with its status and last iterate; it never raises for numerical reasons.
Bad input raises :class:`ProblemError` (field and reason).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping

from . import methods
from .model.problem import KNOWN_EXTRA_KEYS as PROBLEM_EXTRA_KEYS
from .model.problem import (
    MAX_DOFS,
    MAX_FRAMES,
    MAX_MUSCLES,
    MIN_FRAMES,
    MUSCLE_OPTIONAL_KEYS,
    MUSCLE_REQUIRED_KEYS,
    SCHEMA,
    GaitData,
    ProblemError,
)
from .model.problem import REQUIRED_KEYS as PROBLEM_REQUIRED_KEYS
from .model.settings import (
    DYNAMIC_FORMULATIONS,
    MAX_MESH_INTERVALS,
    MAX_NODES,
    METABOLIC_MODELS,
    METHODS,
    DynamicSettings,
    MethodSettings,
    describe_options,
    settings_for,
)
from .numerics.phases import listening as listening_to_phases
from .numerics.progress import IterationInfo, ProgressCallback, SparseProgress
from .result import COLUMNS as RESULT_COLUMNS
from .result import Column, Result, SolveStats, SolveStatus, as_array

if TYPE_CHECKING:
    from .methods.calibration import Calibration
    from .model.calibration import CalibrationRequest

__all__ = [
    "DYNAMIC_FORMULATIONS", "EXAMPLES", "LIMITS", "METHODS", "MUSCLE_OPTIONAL_KEYS", "MUSCLE_REQUIRED_KEYS",
    "PROBLEM_EXTRA_KEYS", "PROBLEM_REQUIRED_KEYS", "RESULT_COLUMNS", "RESULT_TABLES", "SCHEMA", "Column",
    "DynamicSettings", "GaitData", "IterationInfo", "Limits", "METABOLIC_MODELS", "MethodSettings",
    "OpenSimUnavailableError",
    "ProblemError", "ProgressCallback", "Result", "SolveStats", "SolveStatus", "SparseProgress", "as_array",
    "at_frames",
    "describe_options", "emg_block", "estimate_size", "example", "format_study", "id_torques_at", "import_opensim",
    "is_solution", "listening_to_phases", "opensim_available",
    "parse_emg_mapping", "preload", "read_sto", "result_tables", "settings_for", "solve", "solve_checked", "study",
    "trust_report", "validate", "joint_loads", "joint_loads_of", "opensim_files", "with_joint_loads",
    "write_result_sto", "write_sto", "parse_calibration", "calibrate", "joint_loads_table",
    "calibrated_problem",
    "attach_measurements", "check_map", "ultrasound_block",
]


@dataclass(frozen=True)
class Limits:
    """Size limits of an accepted problem (the service refuses larger ones before queueing)."""

    min_frames: int = MIN_FRAMES
    max_frames: int = MAX_FRAMES
    max_muscles: int = MAX_MUSCLES
    max_dofs: int = MAX_DOFS
    max_mesh_intervals: int = MAX_MESH_INTERVALS
    max_nodes: int = MAX_NODES


LIMITS = Limits()


def validate(problem: Mapping[str, Any] | GaitData, method: str, options: Mapping[str, Any] | None = None
             ) -> tuple[GaitData, MethodSettings]:
    """Check a problem, method and options without solving: the typed data and settings (ProblemError otherwise).

    ``options`` may be raw request options or a settings' ``to_dict()``; both check into the same settings.
    """
    return methods.validate(problem, method, options)


def solve_checked(data: GaitData, settings: MethodSettings, on_iteration: ProgressCallback | None = None,
                  group_processes: int = 1) -> Result:
    """Solve what :func:`validate` returned; ``on_iteration`` sees each IPOPT iteration and may return True to stop.

    ``group_processes`` > 1 lets a dynamic method solve up to that many independent groups (both legs) at once, in
    forked processes, when the machine has the cores and this process has a single thread; the result is the
    same as one after the other. Use it when nothing else is solving on the machine."""
    return methods.solve(data, settings, on_iteration, group_processes)


def solve(problem: Mapping[str, Any] | GaitData, method: str, options: Mapping[str, Any] | None = None,
          on_iteration: ProgressCallback | None = None, group_processes: int = 1) -> Result:
    """Validate and solve one problem with one method (see :func:`solve_checked`)."""
    data, settings = validate(problem, method, options)
    return methods.solve(data, settings, on_iteration, group_processes)


def trust_report(result: Result, data: GaitData | None, compare_static: bool = True) -> dict[str, Any]:
    """Checks a person can trust a result by (see :mod:`solver.analysis.report`).

    A dynamic result is compared with static optimization at its points: the static solution it started
    from when it carries one (``Result.static_reference``), else a static solve (with ``compare_static``).
    """
    from .analysis.references import id_torques_at, static_reference
    from .analysis.report import build_report

    id_torques = None if data is None else id_torques_at(result, data)
    static = None
    if compare_static and data is not None:
        static = static_reference(result, data)
    return build_report(result, data, id_torques, static, compare_static=compare_static and data is not None)


def joint_loads(files: Mapping[str, str], result: Result, joints: list[str]) -> dict[str, Any]:
    """The ``joint_loads`` block of a result: OpenSim's JointReaction with its muscle forces, from the OpenSim
    files of its import (``model``, ``ik``, ``id``, ``grf``, ``external_loads``; see
    :mod:`solver.io.opensim_joint_loads`)."""
    from .io.opensim_joint_loads import joint_loads as run

    return run(files, result, joints)


def opensim_files(files: Mapping[str, str | None]) -> dict[str, str]:
    """The given OpenSim files of an import as absolute paths (what ``metadata.opensim_files`` records, so that
    the option joint_loads can find them); ProblemError when only one of grf and external_loads is given."""
    from pathlib import Path

    if bool(files.get("grf")) != bool(files.get("external_loads")):
        missing = "external_loads" if files.get("grf") else "grf"
        raise ProblemError(missing, "joint loads need both the ground reactions (--grf) and the ExternalLoads "
                                    "file that applies them (--external-loads)")
    return {role: str(Path(path).resolve()) for role, path in files.items() if path}


def with_joint_loads(result: Result, block: Mapping[str, Any]) -> Result:
    """The result with its ``joint_loads`` block, and the knee check added to its stored trust report."""
    import dataclasses

    from .analysis.report import VERDICTS, worst
    from .analysis.report_energy import joint_load_checks

    extra = {**result.extra, "joint_loads": dict(block)}
    report = extra.get("report")
    if isinstance(report, dict):
        checks = [*report.get("checks", []), *joint_load_checks(dataclasses.replace(result, extra=extra))]
        verdicts = [c["verdict"] for c in checks]
        extra["report"] = {**report, "checks": checks, "verdict": worst(verdicts),
                           "counts": {v: verdicts.count(v) for v in VERDICTS}}
    return dataclasses.replace(result, extra=extra)


def joint_loads_of(result: Result, data: GaitData, settings: MethodSettings) -> Result:
    """The result with the joint loads its settings ask for (option joint_loads), from the OpenSim files its
    import recorded (``metadata.opensim_files``); unchanged when it asks for none."""
    joints = list(getattr(settings, "joint_loads", ()))
    if not joints:
        return result
    files = ((data.extra.get("metadata") or {}).get("opensim_files") or {})
    return with_joint_loads(result, joint_loads(files, result, joints))


def id_torques_at(result: Result, data: GaitData) -> Any:
    """The ID torques [points, result dofs] (N*m) at the result's times, on the solver's splines of the input
    (None when the result's times or dofs lie outside the data)."""
    from .analysis.references import id_torques_at as sample

    return sample(result, data)


def parse_calibration(request: Mapping[str, Any]) -> CalibrationRequest:
    """Check a calibration request (see :mod:`solver.model.calibration`); ProblemError naming the field."""
    from .model.calibration import parse_calibration as parse

    return parse(request)


def calibrate(request: Mapping[str, Any] | CalibrationRequest, on_iteration: ProgressCallback | None = None
              ) -> Calibration:
    """Estimate muscle-tendon parameters over the request's trials (see :mod:`solver.methods.calibration`)."""
    from .methods.calibration import calibrate as run
    from .model.calibration import CalibrationRequest

    checked = request if isinstance(request, CalibrationRequest) else parse_calibration(request)
    return run(checked, on_iteration)


def calibrated_problem(problem: Mapping[str, Any], calibration: Mapping[str, Any]) -> dict[str, Any]:
    """A problem of the subject with a calibration's muscles (its JSON ``muscles``) substituted by name."""
    from .methods.calibration import calibrated_problem as substitute

    return substitute(dict(problem), dict(calibration))


def estimate_size(data: GaitData, settings: MethodSettings) -> int:
    """Estimated NLP variables plus constraint rows of a validated problem (from :func:`validate`)."""
    from .methods.nlp_size import estimate_size as size

    return size(data.n_frames, data.n_dofs, data.n_muscles, settings)


def study(problem: Mapping[str, Any] | GaitData, method: str | None = None,
          options: Mapping[str, Any] | None = None,
          report: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The seed papers' comparison tables for this data (see :mod:`solver.analysis.study`)."""
    from .analysis.study import run_study

    return run_study(problem, method, options, report)


def format_study(study_result: Mapping[str, Any]) -> str:
    """The study as a printable table (a method's own ``table`` text when it provides one)."""
    if study_result.get("table"):
        return str(study_result["table"])
    from .analysis.study import format_table

    return format_table(study_result)


from .examples import EXAMPLES, example  # noqa: E402
from .io.emg import emg_block  # noqa: E402
from .io.emg import parse_mapping as parse_emg_mapping  # noqa: E402
from .io.measurement_files import attach_measurements, check_map  # noqa: E402

# --- OpenSim files in and out (solver/io/opensim.py runs OpenSim in a fresh interpreter) -------------
from .io.opensim import OpenSimUnavailableError  # noqa: E402
from .io.opensim import import_problem as import_opensim  # noqa: E402
from .io.sto import (  # noqa: E402
    RESULT_TABLES,
    joint_loads_table,
    read_sto,
    result_tables,
    write_result_sto,
    write_sto,
)
from .io.ultrasound import ultrasound_block  # noqa: E402


def at_frames(result: Result, frames: Any) -> Result:
    """A dynamic result resampled from its collocation grid at ``frames`` (see :mod:`solver.io.resample`)."""
    from .io.resample import at_frames as resample

    return resample(result, frames)


def preload() -> None:
    """Import every numerical module now: a solve process does this before it limits its own memory."""
    methods.preload()


def opensim_available() -> bool:
    """Whether the optional ``opensim`` package is installed (import needs it; export does not)."""
    import importlib.util

    return importlib.util.find_spec("opensim") is not None


def is_solution(ended: object) -> bool:
    """Whether ``ended`` is a solve's answer (a Result or a Calibration). It does not load the calibration's module
    (and with it the dynamic methods and scipy's splines): no Calibration exists before that module is loaded."""
    if isinstance(ended, Result):
        return True
    calibration = sys.modules.get("solver.methods.calibration")
    return calibration is not None and isinstance(ended, calibration.Calibration)


def __getattr__(name: str) -> Any:
    """The calibration types, loaded on first use (they need the numerics)."""
    if name == "Calibration":
        from .methods.calibration import Calibration

        return Calibration
    if name == "CalibrationRequest":
        from .model.calibration import CalibrationRequest

        return CalibrationRequest
    raise AttributeError(name)
