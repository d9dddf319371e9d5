"""The energy models agree with OpenSim's own implementations at the same muscle states, per muscle within 1%.

OpenSim (in a fresh interpreter: it cannot share a process with casadi) rebuilds each muscle as a
rigid-tendon DeGrooteFregly2016Muscle at the result's fiber lengths, velocities, activations and
excitations, and evaluates ``Bhargava2004SmoothedMuscleMetabolics`` (smoothing on) and
``Umberger2010MuscleMetabolicsProbe`` (switches off: Umberger 2010; defaults: Uchida 2016). Our functions
are evaluated at the fiber states OpenSim reports, so the comparison is of the energy models alone; the
rates of the result itself (our muscle's active force) are held to 2%: OpenSim's DeGrooteFregly2016
force-velocity curve has d1 = -0.3211, d4 = 0.8825 (fv(0) = 1 exactly), the seed's -0.318 and 0.886.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver import api
from solver.analysis.energy import energy_inputs, muscle_properties
from solver.analysis.metabolics import MODELS

from shared_data import SHARED_DATA, load_shared, needs_shared_data

pytestmark = [
    *needs_shared_data,
    pytest.mark.skipif(not api.opensim_available(), reason="OpenSim's Python package (the opensim extra) is not "
                                                           "installed"),
]

CASES = [("gait10dof18musc_walk_r.json", "static", {}),
         ("gait2392_walk_r.json", "static", {}),
         ("gait10dof18musc_walk_r.json", "tendon-force-implicit", {"mesh_intervals": 40})]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "method", "options"), CASES)
def test_rates_match_opensim_per_muscle(name, method, options):
    from solver.io.opensim_metabolics import evaluate, inputs_at, request_for

    data, settings = api.validate(load_shared(name), method, options)
    result = api.solve_checked(data, settings)
    assert result.converged
    outcome = evaluate(request_for(result, data, settings, list(MODELS)))
    states = outcome["states"]
    assert np.allclose(states["fiber_length"], result.fiber_lengths, rtol=0, atol=1e-9)
    assert np.allclose(states["fiber_velocity"], result.fiber_velocities, rtol=0, atol=1e-9)
    ours = energy_inputs(result, data, muscle_properties(data, settings), passive=settings.passive_fiber_forces)
    same = inputs_at(states, ours)
    for model, function in MODELS.items():
        theirs = np.array(outcome["rates"][model]).mean(axis=0)
        at_same_states = np.asarray(function(same)).mean(axis=0)
        reported = np.array(result.extra["metabolics"][model]["rate"]).mean(axis=0) if model in settings.metabolics \
            else np.asarray(function(ours)).mean(axis=0)
        worst = np.max(np.abs(at_same_states - theirs) / np.abs(theirs))
        print(f"{name} {method} {model}: worst per-muscle mean-rate difference {worst:.2e} at the same states, "
              f"{np.max(np.abs(reported - theirs) / np.abs(theirs)):.2e} for the result's own forces")
        assert worst < 0.01, model
        assert np.all(np.abs(reported - theirs) <= 0.02 * np.abs(theirs)), model


def test_import_records_the_models_total_mass_as_body_mass():
    base = SHARED_DATA.parent / "opensim" / "Pipelines/Gait2392_Simbody/OutputReference"
    if not base.is_dir():
        pytest.skip(f"the upstream OpenSim files are not at {base}")
    problem = api.import_opensim(base / "subject01_simbody.osim", base / "subject01_walk1_ik.mot",
                                 base / "ResultsInverseDynamics/InverseDynamicsOutput.sto", side="r", start=0.6,
                                 end=0.7)
    mass = problem["metadata"]["body_mass"]
    assert mass == pytest.approx(72.6, abs=0.05)  # subject01's scaled gait2392 (its bodies' masses summed)
    data, settings = api.validate(problem, "static", {})
    block = api.solve_checked(data, settings).extra["metabolics"]
    assert block["body_mass_source"] == "metadata.body_mass" and block["body_mass"] == mass
