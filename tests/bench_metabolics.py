"""Benchmark: metabolic energy and knee contact force on the shared gait2392 walking trial (both legs).

Static optimization with passive fiber forces off and a body mass of 72.6 kg (subject01's scaled model);
prints each energy model's mean rate (W, W/kg) and energy, the worst per-muscle difference from OpenSim's
own implementations at the same muscle states, the knee contact peaks in stance from OpenSim's
JointReaction, and how long each part took. Needs ``../shared`` and the ``opensim`` extra for the last two.

    PYTHONPATH=. python tests/bench_metabolics.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from solver import api  # noqa: E402
from solver.analysis.energy import energy_inputs, metabolics_block, muscle_properties  # noqa: E402
from solver.analysis.metabolics import MODELS  # noqa: E402

from shared_data import SHARED_DATA, load_shared  # noqa: E402

BODY_MASS = 72.6
BASE = SHARED_DATA.parent / "opensim" / "Pipelines" / "Gait2392_Simbody"
FILES = {"model": BASE / "OutputReference/subject01_simbody.osim",
         "ik": BASE / "OutputReference/subject01_walk1_ik.mot",
         "id": BASE / "OutputReference/ResultsInverseDynamics/InverseDynamicsOutput.sto",
         "grf": BASE / "subject01_walk1_grf.mot", "external_loads": BASE / "subject01_walk1_grf.xml"}


def main() -> None:
    problem = load_shared("gait2392_walk_both.json")
    data, settings = api.validate(problem, "static", {"passive_fiber_forces": False, "body_mass": BODY_MASS,
                                                      "metabolics": list(MODELS)})
    started = time.perf_counter()
    result = api.solve_checked(data, settings)
    print(f"gait2392_walk_both: {len(result.muscles)} muscles, {result.time.size} frames, static solved in "
          f"{time.perf_counter() - started:.2f} s ({result.status.value})")
    started = time.perf_counter()
    repeats = 20
    for _ in range(repeats):
        metabolics_block(result, data, settings)
    per_call = (time.perf_counter() - started) / repeats
    block = result.extra["metabolics"]
    print(f"metabolics block, three models: {per_call * 1e3:.1f} ms")
    for model in MODELS:
        s = block[model]
        print(f"  {model:13s} mean {s['total_mean_rate']:7.1f} W = {s['mean_rate_per_kg']:.2f} W/kg, "
              f"energy {s['total_energy']:6.1f} J = {s['energy_per_kg']:.2f} J/kg over "
              f"{result.time[-1] - result.time[0]:.2f} s")
    if not api.opensim_available() or not BASE.is_dir():
        print("OpenSim comparison and joint loads skipped: needs the opensim extra and ../shared/opensim")
        return
    from solver.io.opensim_metabolics import evaluate, inputs_at, request_for

    started = time.perf_counter()
    outcome = evaluate(request_for(result, data, settings, list(MODELS)))
    print(f"OpenSim's energy models at the same states: {time.perf_counter() - started:.2f} s")
    ours = energy_inputs(result, data, muscle_properties(data, settings), passive=False)
    same = inputs_at(outcome["states"], ours)
    for model, function in MODELS.items():
        theirs = np.array(outcome["rates"][model]).mean(axis=0)
        at_same = np.abs(np.asarray(function(same)).mean(axis=0) - theirs) / np.abs(theirs)
        reported = np.abs(np.array(block[model]["rate"]).mean(axis=0) - theirs) / np.abs(theirs)
        print(f"  {model:13s} worst per-muscle mean-rate difference: {at_same.max():.2e} at the same states "
              f"({result.muscles[int(at_same.argmax())]}); {reported.max():.2e} with this solver's fiber forces "
              f"({result.muscles[int(reported.argmax())]})")
    started = time.perf_counter()
    loads = api.joint_loads({k: str(v) for k, v in FILES.items()}, result, ["knee_r", "knee_l", "hip_r", "ankle_r"])
    print(f"joint loads (JointReaction, 4 joints): {time.perf_counter() - started:.2f} s")
    t = np.array(loads["time"])
    labels, grf_time, grf, _ = api.read_sto(FILES["grf"])
    stance = np.interp(t, grf_time, grf[:, labels.index("ground_force_vy")]) > 20.0
    knee = np.array(loads["joints"]["knee_r"]["force_magnitude_bw"])
    peaks = [i for i in range(1, t.size - 1) if stance[i] and knee[i] >= knee[i - 1] and knee[i] > knee[i + 1]
             and knee[i] > 0.5 * knee[stance].max()]
    print("  knee_r contact peaks in stance: " + ", ".join(f"{knee[i]:.2f} BW @ {t[i]:.3f} s" for i in peaks))
    for joint, values in loads["joints"].items():
        print(f"  {joint:8s} peak {values['peak_force_bw']:.2f} BW @ {values['peak_time']:.3f} s")


if __name__ == "__main__":
    main()
