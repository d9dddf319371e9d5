"""Hypothesis: random JSON, and valid problems with one part replaced by random JSON, either validate into a
problem that then solves, or are refused with a ProblemError that names a field of the input."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app import request_checks
from solver import api

PROBLEM = api.example(n_frames=8, muscles=2)
KEYS = sorted(PROBLEM)
#: Where a refusal may point: a key of the problem (known or given), the problem as a whole, the options, the method.
ROOTS = {*api.PROBLEM_REQUIRED_KEYS, *api.PROBLEM_EXTRA_KEYS, "problem", "options", "method"}
JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5),
    max_leaves=30)
#: Dynamic solves of accepted random options are run only up to this mesh (larger ones are checked, not solved).
SOLVED_INTERVALS = 12


def _root(field: str) -> str:
    """The first part of a field path: ``muscles`` of ``muscles[1].name``, ``options`` of ``options.tendon``."""
    return field.split(".", 1)[0].split("[", 1)[0]


def _refusal_names_a_field(exc: api.ProblemError, problem: Any, given: set[str] | None = None) -> None:
    roots = ROOTS | (set(problem) if isinstance(problem, dict) else set()) | (given or set())
    assert exc.field and exc.reason, exc
    # A key may itself hold "[" or ".", so a path is also accepted when it starts with a key and a separator.
    named = exc.field in roots or _root(exc.field) in roots or any(
        exc.field.startswith(root) and exc.field[len(root):][:1] in ("[", ".") for root in roots)
    assert named, f"{exc.field!r} names no field of the input"


def _solves(data: api.GaitData, checked: api.MethodSettings) -> None:
    """An accepted problem solves: a result with a status, and torques balanced where it converged."""
    result = api.solve_checked(data, checked)
    assert isinstance(result.status, api.SolveStatus) and result.time.size
    if result.converged and result.muscle_torques is not None:
        tau = api.validate(data, "static")[0].joint_torques
        scale = max(1.0, float(np.max(np.abs(tau))))
        assert result.stats.max_torque_error <= 1e-3 * scale


def _check(problem: Any, method: str = "static", options: Any = None) -> None:
    try:
        request_checks.check_problem(problem)
        request_checks.check_value(options or {}, "options")
        data, checked = api.validate(problem, method, options or {})
    except api.ProblemError as exc:
        _refusal_names_a_field(exc, problem, {"options"})
        return
    assert api.validate(data, method, checked.to_dict())[1] == checked  # the normalized form reads back unchanged
    if getattr(checked, "mesh_intervals", None) in (None, *range(SOLVED_INTERVALS + 1)):
        _solves(data, checked)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(JSON)
def test_random_json_as_a_problem(value) -> None:
    _check(value)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(KEYS), JSON)
def test_a_valid_problem_with_one_key_replaced(key: str, value) -> None:
    problem = copy.deepcopy(PROBLEM)
    problem[key] = value
    _check(problem)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 1), st.sampled_from(sorted(PROBLEM["muscles"][0])), JSON)
def test_a_muscle_parameter_replaced(index: int, key: str, value) -> None:
    problem = copy.deepcopy(PROBLEM)
    problem["muscles"][index][key] = value
    _check(problem)


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(api.METHODS),
       st.dictionaries(st.sampled_from(["mesh_intervals", "tolerance", "tendon", "max_wall_time", "nodes", "x"]),
                       JSON, max_size=3))
def test_random_options(method: str, options) -> None:
    _check(PROBLEM, method, options)


def test_the_checks_themselves_are_not_vacuous() -> None:
    """A valid problem is accepted and solved; garbage is refused at the field that is wrong."""
    _check(copy.deepcopy(PROBLEM))
    bad = copy.deepcopy(PROBLEM)
    bad["muscles"][1]["optimal_fiber_length"] = "long"
    try:
        api.validate(bad, "static")
    except api.ProblemError as exc:
        assert exc.field == "muscles[1].optimal_fiber_length"
    else:
        raise AssertionError("a string fiber length was accepted")
