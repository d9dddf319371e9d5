"""Hypothesis: random JSON, and valid problems with one part replaced by random JSON, never make the
validator (and the service's request checks) raise anything but ProblemError."""

from __future__ import annotations

import copy

from hypothesis import HealthCheck, given, settings, strategies as st

from app import hygiene
from solver import api

PROBLEM = api.example(n_frames=8, muscles=2)
KEYS = sorted(PROBLEM)
JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5),
    max_leaves=30)


def _checks(problem, method: str = "static", options=None) -> None:
    try:
        hygiene.check_problem(problem)
        api.validate(problem, method, options or {})
    except api.ProblemError:
        pass


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(JSON)
def test_random_json_as_a_problem(value) -> None:
    _checks(value)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(KEYS), JSON)
def test_a_valid_problem_with_one_key_replaced(key: str, value) -> None:
    problem = copy.deepcopy(PROBLEM)
    problem[key] = value
    _checks(problem)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 1), st.sampled_from(sorted(PROBLEM["muscles"][0])), JSON)
def test_a_muscle_parameter_replaced(index: int, key: str, value) -> None:
    problem = copy.deepcopy(PROBLEM)
    problem["muscles"][index][key] = value
    _checks(problem)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(api.METHODS), st.dictionaries(st.sampled_from(["mesh_intervals", "tolerance", "tendon",
                                                                      "max_wall_time", "nodes", "x"]), JSON, max_size=3))
def test_random_options(method: str, options) -> None:
    _checks(PROBLEM, method, options)
