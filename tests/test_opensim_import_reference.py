"""The importer reproduces the shared problems from the upstream OpenSim files they were computed from.

``../shared/opensim`` holds the model, IK and ID files; ``../shared/data`` the problems made from them
with OpenSim 4.6 (see its README). The JSON numbers carry 7 significant digits, so a value is compared
within the stated tolerance plus half a unit of its 7th digit; lMT and moment arms (below 1 m) are then
held to 1e-6 m, torques to 1e-6 N*m beyond the file's rounding (its rounding alone reaches 5e-5 N*m for
|tau| > 100). Run with ``-s`` to see the measured differences.
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np
import pytest

from shared_data import SHARED_DATA, load_shared, needs_shared_data

SHARED_OPENSIM = SHARED_DATA.parent / "opensim"
GAIT10 = ("Models/Gait10dof18musc/subject01.osim",
          "Pipelines/Gait10dof18musc/OutputReference/IK/subject01_walk_IK.mot",
          "Pipelines/Gait10dof18musc/OutputReference/ID/Results/subject01_walk_ID.sto")
GAIT2392 = ("Pipelines/Gait2392_Simbody/OutputReference/subject01_simbody.osim",
            "Pipelines/Gait2392_Simbody/OutputReference/subject01_walk1_ik.mot",
            "Pipelines/Gait2392_Simbody/OutputReference/ResultsInverseDynamics/InverseDynamicsOutput.sto")
CASES = {
    "gait10dof18musc_walk_r.json": (GAIT10, "r"),
    "gait10dof18musc_walk_both.json": (GAIT10, "both"),
    "gait2392_walk_r.json": (GAIT2392, "r"),
    "gait2392_walk_both.json": (GAIT2392, "both"),
}
TOLERANCE = {"time": 1e-6, "joint_angles": 1e-6, "muscle_tendon_lengths": 1e-6, "moment_arms": 1e-6,
             "joint_torques": 1e-6}
PARAMETERS = ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "pennation_angle_at_optimal",
              "max_contraction_velocity")

pytestmark = [
    *needs_shared_data,
    pytest.mark.skipif(not SHARED_OPENSIM.is_dir(), reason=f"the upstream OpenSim files are not at {SHARED_OPENSIM}"),
    pytest.mark.skipif(importlib.util.find_spec("opensim") is None,
                       reason="OpenSim's Python package is not installed (pip install '.[opensim]')"),
]


def rounding(reference: np.ndarray) -> np.ndarray:
    """Half a unit of the 7th significant digit of each reference value (0 for exact zeros)."""
    magnitude = np.abs(reference)
    exponent = np.floor(np.log10(np.where(magnitude > 0, magnitude, 1.0)))
    return np.where(magnitude > 0, 0.5 * 10.0 ** (exponent - 6), 0.0)


def import_case(name: str, reference: dict[str, Any]) -> dict[str, Any]:
    """Run the importer on the case's upstream files, windowed by the reference's heel strikes if any."""
    from solver.io.opensim import import_problem

    files, side = CASES[name]
    window = {}
    if "gait_events" in reference:
        window = dict(zip(("start", "end"), reference["gait_events"]["right_heel_strike"]))
    return import_problem(*(SHARED_OPENSIM / f for f in files), side=side, **window)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_importer_reproduces_the_shared_problem(name: str) -> None:
    reference = load_shared(name)
    problem = import_case(name, reference)
    assert problem["dofs"] == reference["dofs"]
    assert [m["name"] for m in problem["muscles"]] == [m["name"] for m in reference["muscles"]]
    got_parameters = np.array([[m[p] for p in PARAMETERS] for m in problem["muscles"]])
    ref_parameters = np.array([[m[p] for p in PARAMETERS] for m in reference["muscles"]])
    assert np.all(np.abs(got_parameters - ref_parameters) <= rounding(ref_parameters) + 1e-12)
    assert len(problem["time"]) == len(reference["time"])
    differences, same_digits = {}, 0
    for key, tolerance in TOLERANCE.items():
        got, ref = np.array(problem[key]), np.array(reference[key])
        assert got.shape == ref.shape, key
        delta = np.abs(got - ref)
        differences[key] = (delta.max(), max(0.0, (delta - rounding(ref)).max()))
        assert np.all(delta <= tolerance + rounding(ref)), f"{key}: max |diff| {delta.max():.3g}"
        same_digits += int(np.sum(np.vectorize(lambda v: float(f"{v:.7g}"))(got) == ref))
    assert np.array_equal(np.array(problem["moment_arms"]) == 0, np.array(reference["moment_arms"]) == 0)
    total = sum(np.size(reference[key]) for key in TOLERANCE)
    print(f"\n{name}: {len(problem['time'])} frames, {len(problem['muscles'])} muscles; "
          + "; ".join(f"max |d {k}| {d:.2e} ({beyond:.1e} beyond rounding)" for k, (d, beyond) in differences.items())
          + f"; {same_digits}/{total} values equal the file's when rounded to 7 digits")
