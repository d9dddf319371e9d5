"""Validation of a calibration: trials solved again without data terms, with the generic and calibrated muscles.

As MRS's validation step: the EMG and ultrasound terms are dropped (weights 0, no EMG band), each trial is
solved once with the model's muscles and once with the calibrated ones, and the fits of the excitations to
the EMG and of the fiber lengths to the ultrasound are reported side by side. On the calibration's own
trials this shows how much the parameters alone explain; a fair validation uses trials the calibration
did not see (``validate`` trials of the request, ``mrs calibrate --validate-on``).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..model.calibration import same_subject
from ..model.problem import GaitData
from ..model.settings import settings_for
from ..numerics.progress import ProgressCallback
from ..result import Result
from . import solve
from .calibration import with_parameters

#: The options that make a solve ignore the measurements (they are still compared with).
WITHOUT_DATA_TERMS = {"emg_weight": 0.0, "emg_band": None, "ultrasound_weight": 0.0}


def fit_summary(result: Result) -> dict[str, Any]:
    """What a validation reports of one solve: its status, the fits, and the peak reserve per dof (N*m)."""
    emg = result.extra.get("emg_fit") or {}
    r = [v["r"] for v in emg.values() if np.isfinite(v.get("r", np.nan))]
    return {"status": result.status.value, "objective": result.objective,
            "emg_mean_r": float(np.mean(r)) if r else None, "emg_fit": emg or None,
            "ultrasound_fit": result.extra.get("ultrasound_fit"),
            "peak_reserve_torques": np.max(np.abs(result.reserve_torques), axis=0).tolist()
            if result.reserve_torques is not None else None}


def validate(calibration: Any, trials: Sequence[GaitData] | None = None, names: Sequence[str] | None = None,
             on_iteration: ProgressCallback | None = None) -> list[dict[str, Any]]:
    """Per trial: the generic and the calibrated model's fits without data terms.

    ``trials`` default to the calibration's own (``held_out`` false); other trials must be of the same subject.
    """
    request = calibration.request
    held_out = trials is not None
    if trials is None:
        trials, names = request.trials, request.trial_names
    else:
        same_subject(request.trials[0], trials, "validate", offset=0)
    names = list(names or [t.name or f"trial {i + 1}" for i, t in enumerate(trials)])
    settings = settings_for(request.method, {**request.settings.to_dict(), **WITHOUT_DATA_TERMS})
    parameters = calibration.parameters()
    out = []
    for name, data in zip(names, trials):
        generic = solve(data, settings, on_iteration)
        calibrated = solve(with_parameters(data, parameters), settings, on_iteration)
        out.append({"name": name, "held_out": held_out, "generic": fit_summary(generic),
                    "calibrated": fit_summary(calibrated)})
    return out
