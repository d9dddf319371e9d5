"""Muscle energy (``solver.analysis.metabolics``): hand-computed landmarks, the smoothed forms against the exact
ones, the result's ``metabolics`` block (energy = integral of the rate, per kg), and the options."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver import api
from solver.analysis.energy import model_summary
from solver.analysis.fiber_types import default_slow_twitch, muscle_mass
from solver.analysis.metabolics import (
    BHARGAVA_LENGTH_CURVE,
    MODELS,
    EnergyInputs,
    bhargava2004,
    piecewise_linear,
    umberger2010,
)


def _inputs(**changes: float) -> EnergyInputs:
    """One muscle at one point: 0.25 kg, half slow twitch, isometric at lMopt unless changed."""
    values = dict(excitation=0.5, activation=0.5, norm_fiber_length=1.0, fiber_velocity=0.0, active_fiber_force=500.0,
                  passive_fiber_force=0.0, active_force_length=1.0, max_isometric_force=1000.0,
                  optimal_fiber_length=0.1, max_contraction_velocity=10.0, mass=0.25, slow_twitch=0.5)
    values.update(changes)
    return EnergyInputs(**{k: np.array([[v]]) for k, v in values.items()})


def test_muscle_mass_is_pcsa_times_density_times_optimal_length():
    assert muscle_mass(1000.0, 0.1, 0.25e6) == pytest.approx(1000.0 / 0.25e6 * 1059.7 * 0.1)


def test_slow_twitch_defaults_match_names_without_side():
    assert default_slow_twitch("soleus_r") == 0.803
    assert default_slow_twitch("soleus_l") == 0.803
    assert default_slow_twitch("vasti_r") == pytest.approx((0.503 + 0.543 + 0.455) / 3, abs=1e-4)
    assert default_slow_twitch("unknown_muscle") == 0.5


def test_length_curve_matches_opensims_points():
    xs, ys = BHARGAVA_LENGTH_CURVE
    assert np.allclose(piecewise_linear(np.array(xs), BHARGAVA_LENGTH_CURVE), ys)
    assert piecewise_linear(np.array(1.25), BHARGAVA_LENGTH_CURVE) == pytest.approx(0.5)


def test_bhargava_isometric_rate_is_activation_plus_maintenance_heat():
    x = _inputs()
    slow, fast = 0.5 * math.sin(math.pi / 4), 0.5 * (1 - math.cos(math.pi / 4))
    expected = 0.25 * (40 * slow + 133 * fast) + 0.25 * 1.0 * (74 * slow + 111 * fast)  # no work, no shortening
    assert float(bhargava2004(x, smoothing=None)[0, 0]) == pytest.approx(expected, rel=1e-12)
    assert float(bhargava2004(x)[0, 0]) == pytest.approx(expected, rel=1e-6)  # v = 0: the steps sit at 1/2 of 0


def test_umberger_isometric_rate_is_activation_maintenance_heat():
    x = _inputs()
    expected = 1.5 * 0.5 ** 0.6 * (128 * 0.5 + 25) * 0.25
    assert float(umberger2010(x, smoothing=None)[0, 0]) == pytest.approx(expected, rel=1e-12)


def test_umberger_shortening_adds_heat_and_positive_work():
    v = -0.2  # m/s: 2 lMopt/s shortening
    x = _inputs(fiber_velocity=v)
    slow, fast = 100 / 4.0 * 2.0, 153 / 10.0 * 2.0  # alpha_s (-vn), alpha_f (-vn)
    heat = 1.5 * 0.5 ** 0.6 * (128 * 0.5 + 25) + 1.5 * 0.25 * (slow * 0.5 + fast * 0.5)
    expected = heat * 0.25 + 500.0 * 0.2
    assert float(umberger2010(x, smoothing=None)[0, 0]) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_smoothed_forms_approach_the_exact_ones_away_from_the_switches(name):
    rng = np.random.default_rng(3)
    n = 200
    x = EnergyInputs(excitation=rng.uniform(0.05, 1, n), activation=rng.uniform(0.05, 1, n),
                     norm_fiber_length=rng.uniform(0.6, 1.4, n), fiber_velocity=rng.choice([-1, 1], n)
                     * rng.uniform(0.05, 0.5, n), active_fiber_force=rng.uniform(10, 900, n),
                     passive_fiber_force=rng.uniform(0, 50, n), active_force_length=rng.uniform(0.3, 1, n),
                     max_isometric_force=np.full(n, 1000.0), optimal_fiber_length=np.full(n, 0.1),
                     max_contraction_velocity=np.full(n, 10.0), mass=np.full(n, 0.25),
                     slow_twitch=rng.uniform(0.3, 0.8, n))
    exact = MODELS[name](x, smoothing=None)
    sharp = MODELS[name](x, smoothing=1e5)
    far = np.abs(x.norm_fiber_length - 1) > 0.01
    far &= np.abs(x.activation - x.excitation) > 0.01
    assert np.allclose(sharp[far], exact[far], rtol=1e-6, atol=1e-9)


def test_smoothed_bhargava_builds_in_casadi():
    import casadi as ca

    e = ca.SX.sym("e")
    x = _inputs()
    symbolic = EnergyInputs(**{**{k: float(getattr(x, k)[0, 0]) for k in x.__dataclass_fields__}, "excitation": e})
    rate = ca.Function("rate", [e], [bhargava2004(symbolic)])
    assert float(rate(0.5)) == pytest.approx(float(bhargava2004(x)[0, 0]), rel=1e-12)


def test_energy_is_the_integral_of_the_rate_and_mean_is_energy_over_duration():
    time = np.linspace(0.0, 2.0, 201)
    rates = np.column_stack([10.0 + 5.0 * np.sin(np.pi * time), np.full_like(time, 3.0)])
    summary = model_summary(time, rates, mass=50.0)
    assert summary["energy"][0] == pytest.approx(20.0, rel=1e-6)  # the sine integrates to 0 over a period
    assert summary["energy"][1] == pytest.approx(6.0)
    assert summary["total_energy"] == pytest.approx(summary["energy"].sum())
    assert summary["total_mean_rate"] == pytest.approx(summary["total_energy"] / 2.0)
    assert summary["mean_rate_per_kg"] == pytest.approx(summary["total_mean_rate"] / 50.0)


def _leg(**options):
    problem = api.example("synthetic-leg")
    return problem, api.solve(problem, "static", options)


def test_static_result_carries_the_default_bhargava_block():
    problem, result = _leg()
    block = result.extra["metabolics"]
    assert block["models"] == ["bhargava2004"]
    rates = np.array(block["bhargava2004"]["rate"])
    assert rates.shape == (len(result.time), len(result.muscles))
    assert np.all(rates > -0.1)  # total power is kept non-negative, up to the smoothing of that condition
    assert np.all(rates.sum(axis=1) > 0)
    assert block["body_mass"] is None and "mean_rate_per_kg" not in block["bhargava2004"]
    assert result.to_dict()["metabolics"]["bhargava2004"]["total_energy"] > 0


def test_body_mass_option_and_metadata_give_rates_per_kg():
    problem, result = _leg(body_mass=70.0, metabolics=["umberger2010", "uchida2016"])
    block = result.extra["metabolics"]
    assert block["body_mass_source"] == "options.body_mass"
    assert block["umberger2010"]["mean_rate_per_kg"] == pytest.approx(block["umberger2010"]["total_mean_rate"] / 70)
    problem["metadata"] = {**problem.get("metadata", {}), "body_mass": 60.0}
    block = api.solve(problem, "static").extra["metabolics"]
    assert block["body_mass"] == 60.0 and block["body_mass_source"] == "metadata.body_mass"


def test_overrides_change_mass_and_fractions():
    problem, base = _leg()
    name = base.muscles[0]
    _, changed = _leg(muscle_specific_tension={name: 0.5e6}, slow_twitch_fraction={name: 0.9})
    masses = changed.extra["metabolics"]["muscle_mass"][0], base.extra["metabolics"]["muscle_mass"][0]
    assert masses[0] == pytest.approx(masses[1] / 2)
    assert changed.extra["metabolics"]["slow_twitch_fraction"][0] == 0.9


def test_none_turns_the_block_off_and_unknown_muscles_are_refused():
    problem, result = _leg(metabolics=["none"])
    assert "metabolics" not in result.extra
    with pytest.raises(api.ProblemError) as error:
        api.validate(problem, "static", {"slow_twitch_fraction": {"nope": 0.5}})
    assert error.value.field == "options.slow_twitch_fraction.nope"
    with pytest.raises(api.ProblemError) as error:
        api.validate(problem, "static", {"metabolics": ["bhargava"]})
    assert error.value.field == "options.metabolics[0]"


def test_trust_report_warns_when_the_rate_per_kg_is_implausible_for_walking():
    problem, result = _leg(body_mass=70.0, metabolics=["bhargava2004"])
    data = api.validate(problem, "static")[0]
    rate = result.extra["metabolics"]["bhargava2004"]["mean_rate_per_kg"]
    check = next(c for c in api.trust_report(result, data)["checks"] if c["name"] == "metabolic_rate")
    assert check["value"] == pytest.approx(rate, abs=1e-4) and check["threshold"] == [2.0, 4.5]
    inside = 2.0 <= rate <= 4.5
    assert check["verdict"] == ("ok" if inside else "warn")
    assert ("implausible for walking" in check["sentence"]) is not inside
    assert "Waters and Mulroy 1999" in check["details"]["source"]
    _, light = _leg(body_mass=10.0)  # the same muscles' energy over a tenth of the mass
    check = next(c for c in api.trust_report(light, data)["checks"] if c["name"] == "metabolic_rate")
    assert check["verdict"] == "warn" and "metabolic rate implausible for walking" in check["sentence"]


def test_summary_prints_each_model():
    from app.cli.solve import summarize

    _, result = _leg(body_mass=70.0, metabolics=["bhargava2004", "uchida2016"])
    text = summarize(result)
    assert "metabolics bhargava2004" in text and "metabolics uchida2016" in text and "W/kg" in text


def test_joint_loads_need_an_import_with_ground_reactions():
    problem = api.example("synthetic-leg")
    with pytest.raises(api.ProblemError) as error:
        api.validate(problem, "static", {"joint_loads": ["knee_r"]})
    assert error.value.field == "options.joint_loads" and "--grf" in error.value.reason
    with pytest.raises(api.ProblemError) as error:
        api.opensim_files({"model": "m.osim", "grf": "grf.mot"})
    assert error.value.field == "external_loads"
    problem["metadata"] = {"opensim_files": api.opensim_files({"model": "m.osim", "grf": "g.mot",
                                                               "external_loads": "l.xml"})}
    assert api.validate(problem, "static", {"joint_loads": ["knee_r"]})[1].joint_loads == ("knee_r",)


def test_a_problem_file_job_cannot_ask_for_joint_loads():
    from app.config import Settings
    from app.submission import submit

    problem = api.example("synthetic-leg")
    problem["metadata"] = {"opensim_files": {"grf": "/x/g.mot", "external_loads": "/x/l.xml"}}
    with pytest.raises(api.ProblemError) as error:  # refused before the queue is touched
        submit(None, Settings(), problem, "static", {"joint_loads": ["knee_r"]})  # type: ignore[arg-type]
    assert error.value.field == "options.joint_loads" and "POST /jobs/import" in error.value.reason
