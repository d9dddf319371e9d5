"""Method dispatch: which solver module runs a method. Both ``api.solve`` and the study call it."""

from __future__ import annotations

from typing import Any, Mapping

import dataclasses

from ..numerics.groups import solve_by_groups  # at import time: a solve under a memory limit cannot map new libraries
from ..model.options import DYNAMIC_FORMULATIONS, PARAMETER_OPTIMIZATION, STATIC, check_method, check_options
from ..model.plausibility import check_plausibility
from ..model.problem import GaitData
from ..numerics.progress import ProgressCallback
from ..result import Result


def prepare(problem: Mapping[str, Any] | GaitData, method: str, options: Mapping[str, Any] | None = None
            ) -> tuple[GaitData, dict[str, Any]]:
    """Check a problem (shape and plausibility), a method and its options; returns the data and full settings."""
    check_method(method)
    settings = check_options(method, options)
    data = problem if isinstance(problem, GaitData) else GaitData.from_dict(problem)
    check_plausibility(data)
    if method == PARAMETER_OPTIMIZATION:
        from .planar_leg import check

        check(data)
    return data, settings


def run(data: GaitData, method: str, settings: dict[str, Any],
        on_iteration: ProgressCallback | None = None) -> Result:
    """Solve checked data with one method and full settings (from :func:`prepare`); plausibility warnings attached,
    and the problem's ``emg`` block carried along (it does not enter the solve yet)."""
    result = _dispatch(data, method, settings, on_iteration)
    warnings = tuple(check_plausibility(data)) + result.warnings
    if "emg" in data.extra:
        result = dataclasses.replace(result, extra={**result.extra, "emg": data.extra["emg"]})
    return dataclasses.replace(result, warnings=warnings) if warnings else result


def _dispatch(data: GaitData, method: str, settings: dict[str, Any],
              on_iteration: ProgressCallback | None) -> Result:
    if method == STATIC:
        from .static import solve_static

        return solve_static(data, settings, on_iteration)
    if method in DYNAMIC_FORMULATIONS:
        from .dynamic import solve_dynamic

        return solve_by_groups(data, settings, lambda part, part_settings, callback:
                               solve_dynamic(part, method, part_settings, callback), on_iteration)
    from .planar_leg import solve

    return solve(data, settings, on_iteration)
