"""The fast checks of a problem's arrays (whole levels at a time, with map and chain) agree with a plain walk of
every element: the same arrays accepted, the same values, and the first bad element named in the refusal."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app import request_checks
from solver import api
from solver.model.checks import finite_array

SHAPE = (3, 2, 2)
LEAF = (st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10**20, 10**20) | st.booleans() | st.none()
        | st.text(alphabet="ab", max_size=2))  # strings the request allows
MOSTLY_FINE_LEAF = st.floats(-1e3, 1e3) | LEAF


def _nested(leaf: st.SearchStrategy, depth: int) -> st.SearchStrategy:
    """Lists nested ``depth`` deep, of random lengths 1-3 (so most do not match SHAPE)."""
    if depth == 0:
        return leaf
    return st.lists(_nested(leaf, depth - 1), min_size=1, max_size=3) | leaf


@st.composite
def _shaped(draw: st.DrawFn, shape: tuple[int, ...] = SHAPE) -> Any:
    """An array of ``shape`` of finite numbers, and in about half of them one element replaced by a random value."""
    value = draw(st.lists(st.floats(-1e3, 1e3) | st.integers(-1000, 1000), min_size=int(np.prod(shape)),
                          max_size=int(np.prod(shape))))
    if draw(st.booleans()):
        value[draw(st.integers(0, len(value) - 1))] = draw(LEAF | _nested(LEAF, 2))
    return np.array(value, dtype=object).reshape(shape).tolist()


ARRAYS = _shaped() | _nested(MOSTLY_FINE_LEAF, 3)


def _first_bad(value: Any, shape: tuple[int, ...], path: str) -> str | None:
    """The reference: the path of the first element (depth first) that is not a finite number at its place."""
    if not shape:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        return None if ok else path
    if not isinstance(value, list) or len(value) != shape[0]:
        return path
    for i, item in enumerate(value):
        bad = _first_bad(item, shape[1:], f"{path}[{i}]")
        if bad is not None:
            return bad
    return None


@settings(max_examples=400, deadline=None)
@given(ARRAYS)
def test_finite_array_accepts_what_the_element_walk_accepts_and_names_its_first_bad_element(value: Any) -> None:
    expected = _first_bad(value, SHAPE, "x")
    if expected is None:
        array = finite_array(value, "x", SHAPE)
        assert array.shape == SHAPE and array.dtype == float
        np.testing.assert_array_equal(array, np.asarray(value, dtype=float))
    else:
        with pytest.raises(api.ProblemError) as info:
            finite_array(value, "x", SHAPE)
        assert info.value.field == expected


def test_finite_array_refuses_an_integer_too_large_for_a_float() -> None:
    with pytest.raises(api.ProblemError) as info:
        finite_array([[1.0, 10**400]], "x", (1, 2))
    assert info.value.field == "x" and "too large" in info.value.reason


def _request_bad(value: Any, path: str) -> str | None:
    """The reference for the request's rule on numbers: finite floats, and integers of at most 2**63."""
    if isinstance(value, list):
        for i, item in enumerate(value):
            bad = _request_bad(item, f"{path}[{i}]")
            if bad is not None:
                return bad
        return None
    if isinstance(value, float):
        return None if math.isfinite(value) else path
    if isinstance(value, int) and not isinstance(value, bool):
        return None if abs(value) <= 2**63 else path
    return None  # strings, booleans and nulls are the solver's to refuse (a short string is fine here)


@settings(max_examples=400, deadline=None)
@given(ARRAYS | _nested(MOSTLY_FINE_LEAF | st.integers(-2**70, 2**70), 4))
def test_the_request_check_of_an_array_names_the_element_the_element_walk_names(value: Any) -> None:
    expected = _request_bad(value, "problem.x")
    if expected is None:
        request_checks.check_value(value, "problem.x")
    else:
        with pytest.raises(api.ProblemError) as info:
            request_checks.check_value(value, "problem.x")
        assert info.value.field == expected


@pytest.mark.parametrize("value,fast", [
    ([[[0.5, 1.0], [2.0, 3.0]], [[4.0, 5.0], [6.0, 7.0]]], True),
    ([[1.0, 2.0], [3.0]], True),  # ragged is the solver's to refuse, not the request's
    ([], True), ([[]], True),
    ([[1.0, 2.0], 3.0], False), ([[1.0, float("nan")]], False), ([[1e308], [1e308]], False),  # the sum overflows
    ([[1.0, 2]], False), ([[True]], False),
])
def test_the_request_fast_path_takes_finite_float_arrays_only(value: list, fast: bool) -> None:
    assert request_checks._finite_floats(value) is fast
