"""Write a calibrated copy of an OpenSim model: the estimated muscle-tendon parameters substituted by name.

The optimal fiber and tendon slack lengths are set as they are. The tendon stiffness kT of this solver's
tendon curve has no property of its own in OpenSim; the copy gets what it means physically, the tendon
strain at one normalized force (``tendon_strain_at_one_norm_force`` of DeGrooteFregly2016 and Thelen2003
muscles, the tendon force-length curve's ``strain_at_one_norm_force`` of Millard2012 muscles), computed
here from kT. OpenSim runs in a fresh interpreter (it cannot share a process with casadi, see
:mod:`solver.io.opensim`), as ``python -m solver.io.opensim_model REQUEST.json OUTCOME.json``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Mapping

from ..model.problem import ProblemError
from .opensim import DEFAULT_TIMEOUT, answer, load_opensim, run_isolated

MODULE = "solver.io.opensim_model"


def tendon_strain_at_one_norm_force(stiffness: float) -> float:
    """The strain of this solver's tendon curve at fT = 1 for a stiffness kT (0.0471 at kT = 35)."""
    from ..model.muscle import tendon_length_from_force

    return float(tendon_length_from_force(1.0, stiffness)) - 1.0


def model_changes(parameters: Mapping[str, Mapping[str, Mapping[str, float]]]) -> dict[str, dict[str, float]]:
    """muscle -> OpenSim-side values to set, from a calibration's ``parameters`` (muscle -> name -> {value})."""
    changes: dict[str, dict[str, float]] = {}
    for muscle, values in parameters.items():
        out = changes.setdefault(muscle, {})
        for name in ("optimal_fiber_length", "tendon_slack_length"):
            if name in values:
                out[name] = float(values[name]["value"])
        if "tendon_stiffness" in values:
            out["tendon_strain"] = tendon_strain_at_one_norm_force(float(values["tendon_stiffness"]["value"]))
    return changes


def write_calibrated_model(model: str | Path, parameters: Mapping[str, Any], output: str | Path,
                           timeout: float | None = DEFAULT_TIMEOUT) -> dict[str, Any]:
    """Write ``output``: ``model`` with a calibration's ``parameters``; returns what was set per muscle.

    ProblemError (field ``model``) when the model cannot be read or lacks a calibrated muscle."""
    request = {"model": str(Path(model).resolve()), "output": str(Path(output).resolve()),
               "changes": model_changes(parameters)}
    return run_isolated(MODULE, request, timeout, "writing the calibrated model")["value"]


def _set_strain(osim: Any, muscle: Any, strain: float) -> str:
    """Set a muscle's tendon strain at one normalized force; the property set, by muscle class."""
    kind = muscle.getConcreteClassName()
    if kind in ("DeGrooteFregly2016Muscle", "Thelen2003Muscle"):
        cast = getattr(osim, kind).safeDownCast(muscle)
        cast.set_tendon_strain_at_one_norm_force(strain)
        return f"{kind}.tendon_strain_at_one_norm_force"
    if kind == "Millard2012EquilibriumMuscle":
        cast = osim.Millard2012EquilibriumMuscle.safeDownCast(muscle)
        cast.upd_TendonForceLengthCurve().set_strain_at_one_norm_force(strain)
        return "Millard2012EquilibriumMuscle.TendonForceLengthCurve.strain_at_one_norm_force"
    raise ProblemError("model", f"muscle {muscle.getName()!r} is a {kind}, whose tendon stiffness this tool cannot "
                                "set; estimate tendon_stiffness only for DeGrooteFregly2016, Thelen2003 or "
                                "Millard2012 muscles")


def _write_here(request: dict[str, Any]) -> dict[str, Any]:
    """The write in this process (OpenSim loaded here)."""
    osim = load_opensim()
    try:
        model = osim.Model(request["model"])
        model.initSystem()
    except RuntimeError as exc:
        raise ProblemError("model", f"{request['model']}: OpenSim cannot load the model: {str(exc).strip()}") from None
    muscles = model.updMuscles()
    names = [muscles.get(i).getName() for i in range(muscles.getSize())]
    written: dict[str, dict[str, Any]] = {}
    for name, change in request["changes"].items():
        if name not in names:
            raise ProblemError("model", f"has no muscle {name!r} (the calibration's muscles must be the model's)")
        muscle = muscles.get(name)
        done: dict[str, Any] = {}
        if "optimal_fiber_length" in change:
            muscle.setOptimalFiberLength(change["optimal_fiber_length"])
            done["optimal_fiber_length"] = change["optimal_fiber_length"]
        if "tendon_slack_length" in change:
            muscle.setTendonSlackLength(change["tendon_slack_length"])
            done["tendon_slack_length"] = change["tendon_slack_length"]
        if "tendon_strain" in change:
            done["tendon_strain_at_one_norm_force"] = change["tendon_strain"]
            done["property"] = _set_strain(osim, muscle, change["tendon_strain"])
        written[name] = done
    model.finalizeConnections()
    model.initSystem()
    model.printToXML(request["output"])
    return written


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(f"usage: python -m {MODULE} REQUEST.json OUTCOME.json (write_calibrated_model's fresh interpreter)")
    sys.exit(answer(_write_here, sys.argv[1], sys.argv[2]))
