"""OpenSim's own muscle energy models evaluated on given muscle states: the independent check of
:mod:`solver.analysis.metabolics`.

Each muscle becomes a rigid-tendon ``DeGrooteFregly2016Muscle`` spanning a slider joint, so that OpenSim
computes its fiber length, velocity and forces from a path length and speed chosen to reproduce the
given fiber length and velocity (lMT = lTs + lM cos(alpha), vMT = vM / cos(alpha)); its activation
state and its control are set to the given values. Then ``Bhargava2004SmoothedMuscleMetabolics``
(smoothing on) and ``Umberger2010MuscleMetabolicsProbe`` (its switches off: Umberger 2010; on, the
defaults: Uchida 2016) report each muscle's rate. OpenSim runs in a fresh interpreter
(``python -m solver.io.opensim_metabolics REQUEST.json OUTCOME.json``; see :mod:`solver.io.opensim`).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any, Mapping, Sequence

import numpy as np

from ..analysis.fiber_types import MUSCLE_DENSITY
from ..analysis.metabolics import EnergyInputs
from ..model.settings import DEFAULT_SPECIFIC_TENSION
from .opensim import DEFAULT_TIMEOUT, answer, load_opensim, run_isolated

MODULE = "solver.io.opensim_metabolics"
#: Umberger2010MuscleMetabolicsProbe's switches per model name.
UMBERGER_SWITCHES = {"umberger2010": False, "uchida2016": True}


def _build(osim: Any, muscles: Sequence[Mapping[str, Any]], passive: bool) -> tuple[Any, list[Any], list[Any]]:
    """A model with one slider and one rigid-tendon DeGrooteFregly2016Muscle per muscle."""
    model = osim.Model()
    coordinates, actuators = [], []
    for k, params in enumerate(muscles):
        body = osim.Body(f"body_{k}", 1.0, osim.Vec3(0), osim.Inertia(1.0))
        joint = osim.SliderJoint(f"slider_{k}", model.getGround(), body)
        joint.updCoordinate().setName(f"x_{k}")
        joint.updCoordinate().setRangeMax(10.0)
        model.addBody(body)
        model.addJoint(joint)
        muscle = osim.DeGrooteFregly2016Muscle()
        muscle.setName(params["name"])
        muscle.set_max_isometric_force(params["max_isometric_force"])
        muscle.set_optimal_fiber_length(params["optimal_fiber_length"])
        muscle.set_tendon_slack_length(params["tendon_slack_length"])
        muscle.set_pennation_angle_at_optimal(params["pennation_angle_at_optimal"])
        muscle.set_max_contraction_velocity(params["max_contraction_velocity"])
        muscle.set_ignore_tendon_compliance(True)
        muscle.set_ignore_passive_fiber_force(not passive)
        muscle.addNewPathPoint(f"origin_{k}", model.getGround(), osim.Vec3(0))
        muscle.addNewPathPoint(f"insertion_{k}", body, osim.Vec3(0))
        model.addForce(muscle)
        coordinates.append(joint)
        actuators.append(muscle)
    return model, coordinates, actuators


def _add_energy_models(osim: Any, model: Any, muscles: Sequence[Mapping[str, Any]], actuators: Sequence[Any],
                       names: Sequence[str]) -> dict[str, Any]:
    """The OpenSim components of each requested model, added to the model."""
    added: dict[str, Any] = {}
    if "bhargava2004" in names:
        bhargava = osim.Bhargava2004SmoothedMuscleMetabolics()
        bhargava.setName("bhargava2004")
        bhargava.set_use_smoothing(True)
        for params, muscle in zip(muscles, actuators):
            bhargava.addMuscle(params["name"], muscle, params["slow_twitch"],
                               params["specific_tension"])
        model.addComponent(bhargava)
        added["bhargava2004"] = bhargava
    for name, on in UMBERGER_SWITCHES.items():
        if name not in names:
            continue
        probe = osim.Umberger2010MuscleMetabolicsProbe(True, True, False, True)
        probe.setName(name)
        probe.set_report_total_metabolics_only(False)
        probe.set_use_Bhargava_recruitment_model(on)
        probe.set_include_negative_mechanical_work(on)
        probe.set_forbid_negative_total_power(on)
        for params in muscles:
            probe.addMuscle(params["name"], params["slow_twitch"])
        model.addProbe(probe)
        added[name] = probe
    return added


def _evaluate_here(request: Mapping[str, Any]) -> dict[str, Any]:
    """Per model, the rate [points][muscles] (W) OpenSim computes at the given states."""
    osim = load_opensim()
    muscles, names = request["muscles"], request["models"]
    model, joints, actuators = _build(osim, muscles, bool(request.get("passive", True)))
    components = _add_energy_models(osim, model, muscles, actuators, names)
    state = model.initSystem()
    for name in UMBERGER_SWITCHES:  # the probe's Python API sets no specific tension: the mass it gives instead
        for params in muscles if name in components else ():
            if params["specific_tension"] != DEFAULT_SPECIFIC_TENSION:
                components[name].useProvidedMass(params["name"], params["max_isometric_force"]
                                                 / params["specific_tension"] * MUSCLE_DENSITY
                                                 * params["optimal_fiber_length"])
    n_points = len(request["activation"])
    rates: dict[str, list[list[float]]] = {name: [] for name in names}
    readers = {"fiber_length": "getFiberLength", "fiber_velocity": "getFiberVelocity",
               "active_fiber_force": "getActiveFiberForce", "passive_fiber_force": "getPassiveFiberForce",
               "active_force_length": "getActiveForceLengthMultiplier"}
    states: dict[str, list[list[float]]] = {key: [] for key in readers}
    for t in range(n_points):
        for k, (params, joint, muscle) in enumerate(zip(muscles, joints, actuators)):
            width = params["optimal_fiber_length"] * math.sin(params["pennation_angle_at_optimal"])
            length, velocity = request["fiber_length"][t][k], request["fiber_velocity"][t][k]
            projected = math.sqrt(max(length ** 2 - width ** 2, 1e-12))
            joint.getCoordinate().setValue(state, params["tendon_slack_length"] + projected, False)
            joint.getCoordinate().setSpeedValue(state, velocity * length / projected)
            muscle.setActivation(state, request["activation"][t][k])
        model.realizeVelocity(state)
        controls = model.updControls(state)
        for k in range(len(muscles)):
            controls.set(k, request["excitation"][t][k])
        model.setControls(state, controls)
        model.realizeDynamics(state)
        for key, reader in readers.items():
            states[key].append([getattr(m, reader)(state) for m in actuators])
        for name, component in components.items():
            if name == "bhargava2004":
                rates[name].append([component.getMuscleMetabolicRate(state, m.getAbsolutePathString())
                                    for m in actuators])
            else:
                values = component.computeProbeInputs(state)
                rates[name].append([values.get(2 + k) for k in range(len(muscles))])
    return {"rates": rates, "states": states}


def request_for(result: Any, data: Any, settings: Any, models: Sequence[str]) -> dict[str, Any]:
    """The request that evaluates ``models`` at a result's muscle states (its muscles' parameters from ``data``)."""
    from ..analysis.energy import muscle_properties

    properties = muscle_properties(data, settings)
    by_name = {m.name: (i, m) for i, m in enumerate(data.muscles)}
    muscles = []
    for name in result.muscles:
        i, m = by_name[name]
        muscles.append({"name": name, "max_isometric_force": m.max_isometric_force,
                        "optimal_fiber_length": m.optimal_fiber_length, "tendon_slack_length": m.tendon_slack_length,
                        "pennation_angle_at_optimal": m.pennation_angle_at_optimal,
                        "max_contraction_velocity": m.max_contraction_velocity,
                        "slow_twitch": float(properties["slow_twitch"][i]),
                        "specific_tension": float(properties["specific_tension"][i])})
    activation = np.clip(result.activations, 0.0, 1.0)
    excitation = activation if result.excitations is None else np.clip(result.excitations, 0.0, 1.0)
    return {"models": list(models), "passive": bool(getattr(settings, "passive_fiber_forces", True)),
            "muscles": muscles, "excitation": excitation.tolist(), "activation": activation.tolist(),
            "fiber_length": result.fiber_lengths.tolist(), "fiber_velocity": result.fiber_velocities.tolist()}


def inputs_at(states: Mapping[str, Any], inputs: EnergyInputs) -> EnergyInputs:
    """``inputs`` with the fiber states and forces OpenSim computed (``evaluate(...)["states"]``) substituted."""
    length = np.array(states["fiber_length"])
    return dataclasses.replace(inputs, norm_fiber_length=length / inputs.optimal_fiber_length,
                               fiber_velocity=np.array(states["fiber_velocity"]),
                               active_fiber_force=np.array(states["active_fiber_force"]),
                               passive_fiber_force=np.array(states["passive_fiber_force"]),
                               active_force_length=np.array(states["active_force_length"]))


def evaluate(request: Mapping[str, Any], timeout: float | None = DEFAULT_TIMEOUT) -> dict[str, Any]:
    """OpenSim's rates at the request's states, in a fresh interpreter (see the module docstring).

    ``request``: ``models``, ``passive``, ``muscles`` (name, the Hill parameters, ``slow_twitch``,
    ``specific_tension``), and ``excitation``, ``activation``, ``fiber_length``, ``fiber_velocity``
    as [points][muscles] lists.
    """
    return run_isolated(MODULE, dict(request), timeout, "OpenSim's energy models")["value"]


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(f"usage: python -m {MODULE} REQUEST.json OUTCOME.json (evaluate's fresh interpreter)")
    sys.exit(answer(_evaluate_here, sys.argv[1], sys.argv[2]))
