"""Checks of JSON values shared by the problem and its measurement blocks: numbers and nested arrays."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ProblemError


def number(value: Any, field_name: str) -> float:
    """A finite JSON number (not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProblemError(field_name, f"must be a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise ProblemError(field_name, "must be a finite number")
    return float(value)


def finite_array(value: Any, path: str, shape: tuple[int, ...]) -> np.ndarray:
    """A finite float array of the given shape from nested JSON lists, the first bad element named in the error."""
    _check_nested_shape(value, shape, path)
    array = np.asarray(value, dtype=float)
    bad = np.argwhere(~np.isfinite(array))
    if bad.size:
        index = "".join(f"[{i}]" for i in bad[0])
        raise ProblemError(path + index, "must be a finite number")
    return array


#: The element types of a row that need no further look (a bool is an int to ``isinstance``, not to ``type``).
_PLAIN_NUMBERS = {float, int}


def _check_nested_shape(value: Any, shape: tuple[int, ...], path: str) -> None:
    if not shape:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            if value is None:
                raise ProblemError(path, "must be a finite number, got null")
            raise ProblemError(path, f"must be a number, got {type(value).__name__}")
        return
    if not isinstance(value, list):
        raise ProblemError(path, f"must be a list of length {shape[0]}, got {type(value).__name__}")
    if len(value) != shape[0]:
        raise ProblemError(path, f"must have length {shape[0]} to match the other arrays, got {len(value)}")
    if len(shape) == 1:
        if not {type(v) for v in value} <= _PLAIN_NUMBERS:  # the element-by-element walk only to name the bad one
            for i, v in enumerate(value):
                _check_nested_shape(v, (), f"{path}[{i}]")
    elif len(shape) > 2 or not all(type(v) is list and len(v) == shape[1] and {type(x) for x in v} <= _PLAIN_NUMBERS
                                   for v in value):  # a matrix of plain numbers needs no path per row either
        for i, v in enumerate(value):
            _check_nested_shape(v, shape[1:], f"{path}[{i}]")
