"""The solver's one door: ``validate``, ``solve`` and ``study``. The app imports nothing else of solver.

``solve`` returns the result object as a JSON-ready dict (the HTTP API serves exactly this).
Its keys are documented in :mod:`solver.result`. A solve that IPOPT does not finish with
success is returned with ``converged: false`` and IPOPT's ``solver_status``; it never raises
for numerical reasons. Bad input raises :class:`ProblemError` (field and reason).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

from .options import FORMULATIONS, DYNAMIC_FORMULATIONS, PARAMETER_OPTIMIZATION, STATIC, check_formulation, check_options, describe_options
from .problem import KNOWN_EXTRA_KEYS as PROBLEM_EXTRA_KEYS
from .problem import REQUIRED_KEYS as PROBLEM_REQUIRED_KEYS
from .problem import GaitData, ProblemError
from .progress import IterationInfo, ProgressCallback

__all__ = [
    "FORMULATIONS",
    "GaitData",
    "IterationInfo",
    "PROBLEM_EXTRA_KEYS",
    "PROBLEM_REQUIRED_KEYS",
    "ProblemError",
    "ProgressCallback",
    "describe_options",
    "format_study",
    "solve",
    "study",
    "validate",
]


def validate(problem: Mapping[str, Any] | GaitData, formulation: str, options: Mapping[str, Any] | None = None
             ) -> tuple[GaitData, dict[str, Any]]:
    """Check a problem, method and options without solving; returns the parsed data and full settings."""
    check_formulation(formulation)
    settings = check_options(formulation, options)
    data = problem if isinstance(problem, GaitData) else GaitData.from_dict(problem)
    if formulation == PARAMETER_OPTIMIZATION:
        from .planar_leg import check_planar_leg_problem

        check_planar_leg_problem(data)
    return data, settings


def solve(problem: Mapping[str, Any] | GaitData, formulation: str, options: Mapping[str, Any] | None = None,
          on_iteration: ProgressCallback | None = None) -> dict[str, Any]:
    """Solve one problem with one method; ``on_iteration`` sees each IPOPT iteration and may return True to stop."""
    data, settings = validate(problem, formulation, options)
    if formulation == STATIC:
        from .static import solve_static

        return solve_static(data, settings, on_iteration).to_dict()
    if formulation in DYNAMIC_FORMULATIONS:
        from .dynamic import solve_dynamic

        return solve_dynamic(data, formulation, settings, on_iteration).to_dict()
    from .planar_leg import solve_parameter_optimization

    return solve_parameter_optimization(data, settings, on_iteration).to_dict()


def study(problem: Mapping[str, Any] | GaitData, formulation: str | None = None,
          options: Mapping[str, Any] | None = None,
          report: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The seed papers' comparison tables for this data (see :mod:`solver.study`)."""
    from .study import run_study

    return run_study(problem, formulation, options, report)


def format_study(study_result: Mapping[str, Any]) -> str:
    """The study as a printable table (a method's own ``table`` text when it provides one)."""
    if study_result.get("table"):
        return str(study_result["table"])
    from .study import format_table

    return format_table(study_result)
