"""Joint loads (``solver.io.opensim_joint_loads``) on the shared gait2392 walking trial: the knee contact force.

Static optimization of both legs (passive fiber forces off), then OpenSim's JointReaction with those
muscle forces, the residuals about every other coordinate and the trial's ground reactions. The right
knee's reaction on the tibia must show the two stance peaks of walking (loading response and push-off)
and a peak of 2 to 5 body weights, as instrumented knees measure (Kutzner et al. 2010: about 2.5 BW).
"""

from __future__ import annotations

import numpy as np
import pytest

from solver import api

from shared_data import SHARED_DATA, load_shared, needs_shared_data

BASE = SHARED_DATA.parent / "opensim" / "Pipelines" / "Gait2392_Simbody"
FILES = {"model": BASE / "OutputReference/subject01_simbody.osim",
         "ik": BASE / "OutputReference/subject01_walk1_ik.mot",
         "id": BASE / "OutputReference/ResultsInverseDynamics/InverseDynamicsOutput.sto",
         "grf": BASE / "subject01_walk1_grf.mot", "external_loads": BASE / "subject01_walk1_grf.xml"}

pytestmark = [
    *needs_shared_data,
    pytest.mark.skipif(not BASE.is_dir(), reason=f"the upstream OpenSim files are not at {BASE}"),
    pytest.mark.skipif(not api.opensim_available(), reason="OpenSim's Python package (the opensim extra) is not "
                                                           "installed"),
]


def _stance(time: np.ndarray) -> np.ndarray:
    """Where the right foot's force plate (ground_force_vy, applied to calcn_r) carries more than 20 N."""
    labels, grf_time, values, _ = api.read_sto(FILES["grf"])
    vertical = np.interp(time, grf_time, values[:, labels.index("ground_force_vy")])
    return vertical > 20.0


@pytest.mark.slow
def test_knee_contact_force_has_two_stance_peaks_of_two_to_five_body_weights():
    data, settings = api.validate(load_shared("gait2392_walk_both.json"), "static", {"passive_fiber_forces": False})
    result = api.solve_checked(data, settings)
    block = api.joint_loads({k: str(v) for k, v in FILES.items()}, result, ["knee_r", "hip_r"])
    assert block["body_weight"] == pytest.approx(72.6 * 9.80665, rel=1e-3)
    time = np.array(block["time"])
    knee = np.array(block["joints"]["knee_r"]["force_magnitude_bw"])
    assert np.allclose(knee, np.linalg.norm(np.array(block["joints"]["knee_r"]["force"]), axis=1)
                       / block["body_weight"])
    stance = _stance(time)
    inside = np.flatnonzero(stance[1:-1] & (knee[1:-1] >= knee[:-2]) & (knee[1:-1] > knee[2:])) + 1
    peaks = [i for i in inside if knee[i] > 0.5 * knee[stance].max()]
    print("knee contact peaks:", ", ".join(f"{knee[i]:.2f} BW @ {time[i]:.3f} s" for i in peaks))
    assert len(peaks) == 2
    assert 2.0 <= knee[stance].max() <= 5.0
    assert all(1.5 <= knee[i] <= 5.0 for i in peaks)
    first, second = peaks
    dip = knee[first:second + 1].min()
    assert dip < 0.9 * min(knee[first], knee[second])  # two distinct peaks, a valley between them in mid-stance
    assert np.all(knee[~stance] < 1.5)  # swing: the muscles and the shank's inertia only
