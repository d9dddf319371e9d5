"""Calibration: muscle-tendon parameters estimated over several trials in one NLP.

Checked against a synthetic subject whose true parameters are known (solver.examples.subject: the
synthetic leg with gastroc_r and soleus_r scaled, its trials simulated with the true compliant muscles),
and against the physics every trial's solution must keep (torque balance, EMG band)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from solver import api
from solver.examples import subject
from solver.model.calibration import parse_calibration


@pytest.fixture(scope="module")
def request_raw() -> dict:
    return subject.make_request(n_frames=51)


@pytest.fixture(scope="module")
def calibration(request_raw: dict):
    return api.calibrate({**request_raw, "validate": True})


def test_two_trials_recover_the_true_scale_factors_within_2_percent(calibration) -> None:
    assert calibration.converged, calibration.message
    for parameter, by_muscle in calibration.scales.items():
        for muscle, scale in by_muscle.items():
            true = subject.TRUE_SCALES[muscle][parameter]
            assert scale == pytest.approx(true, rel=0.02), (parameter, muscle)


def test_the_calibrated_muscles_carry_the_estimated_values_and_keep_the_others(calibration, request_raw) -> None:
    out = calibration.to_dict()
    model = {m["name"]: m for m in request_raw["trials"][0]["muscles"]}
    for muscle in out["muscles"]:
        estimated = out["parameters"].get(muscle["name"], {})
        for key in ("optimal_fiber_length", "tendon_slack_length", "max_isometric_force"):
            expected = estimated[key]["value"] if key in estimated else model[muscle["name"]][key]
            assert muscle[key] == pytest.approx(expected, rel=1e-12)
    lopt = out["parameters"]["soleus_r"]["optimal_fiber_length"]
    assert lopt["value"] == pytest.approx(lopt["scale"] * lopt["model_value"], rel=1e-12)
    assert out["stats"]["total_seconds"] > 0 and out["stats"]["n_trials"] == 2


def test_every_trial_balances_its_torques_with_the_calibrated_muscles(calibration, request_raw) -> None:
    for raw, result in zip(request_raw["trials"], calibration.results):
        peak = np.abs(np.asarray(raw["joint_torques"])).max(axis=0)
        assert result.stats.max_torque_error < 1e-6 * peak.max()
        assert np.all(np.abs(result.reserve_torques).max(axis=0) <= 0.01 * peak)


def test_an_emg_band_of_zero_reproduces_the_scaled_emg(calibration, request_raw) -> None:
    """EMG-driven (band 0, scales fixed at 1 here): the excitation is the EMG at every collocation point."""
    for data, result in zip(parse_calibration(request_raw).trials, calibration.results):
        emg = data.emg.at(data.muscle_names, result.time, False, 0.0)
        scales = np.array([result.extra["emg_scales"][m] for m in data.muscle_names])
        assert np.max(np.abs(result.excitations - scales * emg)) < 1e-6


def test_ultrasound_fits_improve_from_generic_to_calibrated_in_the_validation(calibration) -> None:
    assert len(calibration.validation) == 2
    for check in calibration.validation:
        assert not check["held_out"] and check["generic"]["status"] == check["calibrated"]["status"] == "converged"
        for muscle in subject.TRUE_SCALES:
            generic = check["generic"]["ultrasound_fit"][muscle]["rms_mm"]
            calibrated = check["calibrated"]["ultrasound_fit"][muscle]["rms_mm"]
            assert calibrated < 3.0 and generic > 2 * calibrated, (muscle, generic, calibrated)


def test_a_held_out_trial_is_validated_and_must_be_of_the_same_subject(request_raw) -> None:
    held_out = subject.trial_problem(subject.TrialShape("slow walk", 1.3, 0.9, 0.8), n_frames=41)
    checked = parse_calibration({**request_raw, "validate": [held_out]})
    assert checked.validate and len(checked.validation_trials) == 1
    other = copy.deepcopy(held_out)
    other["muscles"][3]["optimal_fiber_length"] *= 1.1
    with pytest.raises(api.ProblemError) as error:
        parse_calibration({**request_raw, "validate": [other]})
    assert error.value.field == "validate[0].muscles" and other["muscles"][3]["name"] in error.value.reason


def _bad(request_raw: dict, **changes) -> api.ProblemError:
    raw = copy.deepcopy(request_raw)
    for path, value in changes.items():
        target, *keys = path.split("__")
        node = raw
        parts = [target, *keys]
        for key in parts[:-1]:
            node = node[int(key) if key.isdigit() else key]
        node[int(parts[-1]) if parts[-1].isdigit() else parts[-1]] = value
    with pytest.raises(api.ProblemError) as error:
        parse_calibration(raw)
    return error.value


@pytest.mark.parametrize("changes, field, words", [
    ({"method": "static"}, "method", "dynamic formulation"),
    ({"trials": []}, "trials", "1 to"),
    ({"trials__1__time__3": -1.0}, "trials[1].time[3]", ""),
    ({"estimate": {}}, "estimate", "at least one"),
    ({"estimate__optimal_fiber_length__muscles": ["gastroc"]}, "estimate.optimal_fiber_length.muscles[0]",
     "did you mean 'gastroc_r'"),
    ({"estimate__tendon_slack_length__bounds": [1.1, 1.5]}, "estimate.tendon_slack_length.bounds", "0 < low <= 1"),
    ({"estimate__pennation": {"muscles": ["soleus_r"]}}, "estimate.pennation", "not an estimable parameter"),
    ({"couple": {"tendon_stiffness": [["soleus_r", "vasti_r"]]}}, "couple.tendon_stiffness[0]",
     "not one of estimate.tendon_stiffness.muscles"),
    ({"options": {"emg_weight": 1.0}}, "options.emg_weight", "set by track"),
    ({"options": {"tendon": "rigid"}}, "options.tendon", "compliant"),
    ({"track": {"emg": {"weight": -1}}}, "track.emg.weight", "at least 0"),
    ({"track": {"ultrasound": {"weight": "lots"}}}, "track.ultrasound.weight", ""),
    ({"track": {"emg": {"band": 2}}}, "track.emg.band", ""),
    ({"tracks": {}}, "tracks", "did you mean 'track'"),
    ({"validate": "yes"}, "validate", "true, false, or a list"),
])
def test_a_bad_request_names_the_field(request_raw, changes, field, words) -> None:
    error = _bad(request_raw, **changes)
    assert error.field == field and words in error.reason, (error.field, error.reason)


def test_trials_of_different_muscles_are_refused(request_raw) -> None:
    raw = copy.deepcopy(request_raw)
    raw["trials"][1]["muscles"][0]["name"] = "other"
    del raw["trials"][1]["emg"]
    with pytest.raises(api.ProblemError) as error:
        parse_calibration(raw)
    assert error.value.field == "trials[1].muscles" and "same muscles" in error.value.reason


def test_the_shipped_subject_examples_are_a_problem_with_measurements_and_a_calibration_request() -> None:
    walk, _settings = api.validate(api.example("synthetic-subject-walk"), "static")
    assert walk.emg is not None and walk.ultrasound is not None
    request = parse_calibration(api.example("synthetic-subject-calibration"))
    assert len(request.trials) == 2 and {e.parameter for e in request.estimates} == set(
        subject.TRUE_SCALES["soleus_r"])
