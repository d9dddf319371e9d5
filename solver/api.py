"""The solver's one door: ``validate``, ``solve``, ``study``, the examples and the limits.

The app imports nothing else of ``solver``. ``solve`` returns a frozen :class:`Result` whose
``status`` is a :class:`SolveStatus`; call ``Result.to_dict()`` at the edges (HTTP, CLI, storage).
A solve that does not converge is returned with its status and last iterate; it never raises for
numerical reasons. Bad input raises :class:`ProblemError` (field and reason).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

from . import methods
from .model.options import DYNAMIC_FORMULATIONS, MAX_MESH_INTERVALS, MAX_NODES, METHODS, describe_options
from .model.problem import KNOWN_EXTRA_KEYS as PROBLEM_EXTRA_KEYS
from .model.problem import MAX_DOFS, MAX_FRAMES, MAX_MUSCLES, MIN_FRAMES, MUSCLE_OPTIONAL_KEYS, MUSCLE_REQUIRED_KEYS
from .model.problem import REQUIRED_KEYS as PROBLEM_REQUIRED_KEYS
from .model.problem import SCHEMA, GaitData, ProblemError
from .analysis.report import build_report
from .analysis.references import report_inputs
from .numerics.progress import IterationInfo, ProgressCallback
from .result import Result, SolveStats, SolveStatus

__all__ = [
    "DYNAMIC_FORMULATIONS",
    "EXAMPLES",
    "LIMITS",
    "METHODS",
    "MUSCLE_OPTIONAL_KEYS",
    "MUSCLE_REQUIRED_KEYS",
    "PROBLEM_EXTRA_KEYS",
    "PROBLEM_REQUIRED_KEYS",
    "SCHEMA",
    "GaitData",
    "IterationInfo",
    "Limits",
    "ProblemError",
    "ProgressCallback",
    "Result",
    "SolveStats",
    "SolveStatus",
    "OpenSimUnavailableError",
    "check_method_options",
    "describe_options",
    "at_frames",
    "emg_block",
    "parse_emg_mapping",
    "estimate_size",
    "example",
    "import_opensim",
    "opensim_available",
    "read_sto",
    "result_tables",
    "write_result_sto",
    "write_sto",
    "format_study",
    "solve",
    "study",
    "trust_report",
    "validate",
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
             ) -> tuple[GaitData, dict[str, Any]]:
    """Check a problem, method and options without solving; returns the parsed data and full settings."""
    return methods.prepare(problem, method, options)


def check_method_options(method: str, options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Check a method and its options before the problem exists (an import job); returns the full settings."""
    from .model.options import check_method, check_options

    check_method(method)
    return check_options(method, options)


def solve(problem: Mapping[str, Any] | GaitData, method: str, options: Mapping[str, Any] | None = None,
          on_iteration: ProgressCallback | None = None) -> Result:
    """Solve one problem with one method; ``on_iteration`` sees each IPOPT iteration and may return True to stop."""
    data, settings = methods.prepare(problem, method, options)
    return methods.run(data, method, settings, on_iteration)


def trust_report(result: Mapping[str, Any], problem: Mapping[str, Any], compare_static: bool = True,
                 static_reference: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Checks a person can trust a result by (see :mod:`solver.report`); dynamic methods are compared with static.

    Pass a dynamic ``Result``'s ``static_reference`` to compare with the static solution it started
    from (at its own points) instead of solving static optimization again.
    """
    torques, static = report_inputs(result, problem, compare_static, static_reference)
    return build_report(result, problem, torques, static)


def estimate_size(data: GaitData, method: str, settings: Mapping[str, Any]) -> int:
    """Estimated NLP variables plus constraint rows of a validated problem (from :func:`validate`)."""
    from .methods.nlp_size import estimate_size as size

    return size(data.n_frames, data.n_dofs, data.n_muscles, method, settings)


def study(problem: Mapping[str, Any] | GaitData, method: str | None = None,
          options: Mapping[str, Any] | None = None,
          report: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The seed papers' comparison tables for this data (see :mod:`solver.study`)."""
    from .analysis.study import run_study

    return run_study(problem, method, options, report)


def format_study(study_result: Mapping[str, Any]) -> str:
    """The study as a printable table (a method's own ``table`` text when it provides one)."""
    if study_result.get("table"):
        return str(study_result["table"])
    from .analysis.study import format_table

    return format_table(study_result)


#: Problems the project synthesizes itself (name -> one-line description).
EXAMPLES: dict[str, str] = {
    "synthetic-leg": "hip, knee and ankle over a gait-like cycle, nine gait10dof18musc-like muscles, "
                     "torques from a gait-like activation pattern (101 frames)",
    "synthetic-2dof": "two joints, six muscles, torques from a chosen activation pattern (small, fast)",
}


def example(name: str = "synthetic-2dof", **parameters: Any) -> dict[str, Any]:
    """A synthesized problem in the gait-data schema (see :data:`EXAMPLES`)."""
    if name not in EXAMPLES:
        raise ProblemError("example", f"unknown example {name!r}; choose one of {', '.join(EXAMPLES)}")
    if name == "synthetic-leg":
        from .examples.leg import make_problem as make_leg

        return make_leg(**parameters)
    from .examples.two_dof import make_problem

    return make_problem(**parameters)


# --- OpenSim files in and out (solver/opensim_import.py runs OpenSim in a fresh interpreter) -------

from .io.opensim import OpenSimUnavailableError  # noqa: E402
from .io.opensim import import_problem as import_opensim  # noqa: E402
from .io.emg import emg_block  # noqa: E402
from .io.emg import parse_mapping as parse_emg_mapping  # noqa: E402
from .io.resample import at_frames  # noqa: E402
from .io.sto import read_sto, result_tables, write_result_sto, write_sto  # noqa: E402


def opensim_available() -> bool:
    """Whether the optional ``opensim`` package is installed (import needs it; export does not)."""
    import importlib.util

    return importlib.util.find_spec("opensim") is not None
