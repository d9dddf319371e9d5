"""The subject-specific shared data (../shared/data): slack tendons and EMG tracking on the MRS EMG-walking
subject, and the calibration of the MRS ultrasound subject's gastrocnemius over its three trials."""

from __future__ import annotations

import numpy as np
import pytest

from solver import api

from shared_data import load_shared, needs_shared_data

pytestmark = [*needs_shared_data, pytest.mark.slow]
NO_PASSIVE = {"passive_fiber_forces": False}
US_TRIALS = ("mrs_ustrial1_l.json", "mrs_ustrial2_l.json", "mrs_ustrial4_l.json")


def reserve_share(result: api.Result, problem: dict) -> np.ndarray:
    """Peak |reserve| per dof over peak |ID torque|."""
    return np.max(np.abs(result.reserve_torques), axis=0) / np.max(np.abs(problem["joint_torques"]), axis=0)


@pytest.fixture(scope="module")
def emgwalk() -> dict:
    return load_shared("mrs_emgwalk_l.json")


@pytest.fixture(scope="module")
def emgwalk_solutions(emgwalk: dict) -> dict[str, api.Result]:
    """Static and the four formulations on the generic model, whose semimem_l tendon goes slack."""
    return {m: api.solve(emgwalk, m, NO_PASSIVE) for m in ("static", *api.DYNAMIC_FORMULATIONS)}


@pytest.mark.parametrize("method", ["static", *api.DYNAMIC_FORMULATIONS])
def test_a_slack_tendon_is_warned_about_and_every_method_converges_with_small_reserves(emgwalk, emgwalk_solutions,
                                                                                      method):
    result = emgwalk_solutions[method]
    assert result.converged, (method, result.message)
    assert np.all(reserve_share(result, emgwalk) <= 0.01), method
    assert result.stats.max_torque_error < 1e-6 * np.max(np.abs(emgwalk["joint_torques"]))
    assert any("semimem_l" in w and "slack" in w for w in result.warnings), result.warnings


def test_the_four_formulations_agree_within_1_percent_with_slack_tendons(emgwalk_solutions):
    objectives = [emgwalk_solutions[m].objective for m in api.DYNAMIC_FORMULATIONS]
    assert max(objectives) / min(objectives) - 1 < 0.01


def test_emg_tracking_makes_the_excitations_follow_the_emg_with_small_reserves(emgwalk, emgwalk_solutions):
    """emg_weight 100: the ratio of MRS's EMG example (wEMG 0.1 against wAct 0.001)."""
    def mean_r(result: api.Result) -> float:
        return float(np.mean([fit["r"] for fit in result.extra["emg_fit"].values()]))

    tracked = api.solve(emgwalk, "tendon-force-implicit", {**NO_PASSIVE, "emg_weight": 100.0})
    assert tracked.converged, tracked.message
    assert mean_r(tracked) > 0.8 > 0.5 > mean_r(emgwalk_solutions["tendon-force-implicit"])
    assert np.all(reserve_share(tracked, emgwalk) <= 0.01)
    scales = tracked.extra["emg_scales"]
    assert set(scales) == set(tracked.extra["emg_fit"]) and all(0.01 <= s <= 5.0 for s in scales.values())


def test_calibrating_the_ultrasound_trials_brings_med_gas_within_a_few_mm():
    trials = [load_shared(name) for name in US_TRIALS]
    gastrocs = ["med_gas_l", "lat_gas_l"]
    request = {
        "trials": trials, "method": "tendon-force-implicit",
        "estimate": {"optimal_fiber_length": {"muscles": gastrocs, "bounds": [0.7, 1.5]},
                     "tendon_slack_length": {"muscles": gastrocs, "bounds": [0.7, 1.5]},
                     "tendon_stiffness": {"muscles": [*gastrocs, "soleus_l"], "bounds": [0.2, 1.2]}},
        "couple": {"optimal_fiber_length": [gastrocs], "tendon_stiffness": [[*gastrocs, "soleus_l"]]},
        "track": {"ultrasound": {"weight": 1.0}, "emg": {"weight": 0.1}}}
    calibration = api.calibrate(request)
    assert calibration.converged, calibration.message
    out = calibration.to_dict()
    for trial, raw in zip(out["trials"], trials):
        assert trial["ultrasound_fit"]["med_gas_l"]["rms_mm"] < 8.0, trial
        peak = np.max(np.abs(raw["joint_torques"]), axis=0)
        assert np.all(np.asarray(trial["peak_reserve_torques"]) <= 0.01 * peak), trial
    lopt = out["parameters"]["med_gas_l"]["optimal_fiber_length"]
    assert lopt["scale"] == out["parameters"]["lat_gas_l"]["optimal_fiber_length"]["scale"]  # coupled
    assert 0.7 < lopt["scale"] < 1.5  # an interior optimum, not a bound
    assert any("emg" in w for w in out["warnings"])  # these trials have no EMG
