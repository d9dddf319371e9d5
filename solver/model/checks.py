"""Checks of JSON values shared by the problem and its measurement blocks: numbers and nested arrays."""

from __future__ import annotations

import math
from itertools import chain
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
    leaves = nested_leaves(value, shape) if shape else None
    if leaves is None or not set(map(type, leaves)) <= _PLAIN_NUMBERS:
        _name_bad_element(value, shape, path)  # raises, unless a scalar is fine
        array = np.asarray(value, dtype=float)
    else:  # the flat leaves as they are: faster than numpy's walk of the nested lists
        try:
            array = np.fromiter(leaves, dtype=float, count=len(leaves)).reshape(shape)
        except OverflowError:
            raise ProblemError(path, "holds an integer too large for a float") from None
    if not np.isfinite(array).all():
        index = "".join(f"[{i}]" for i in np.argwhere(~np.isfinite(array))[0])
        raise ProblemError(path + index, "must be a finite number")
    return array


#: The element types of leaves that need no further look (a bool is an int to ``isinstance``, not to ``type``).
_PLAIN_NUMBERS = {float, int}
_LIST = {list}


def nested_leaves(value: Any, shape: tuple[int, ...]) -> list | None:
    """The leaves of ``value``, nested lists of exactly ``shape``, flattened; ``None`` when some level is not a list of
    its length. Each level is looked at with ``map`` and ``chain``: no Python loop per element, as most of a problem's
    numbers are in such arrays."""
    level = [value]
    for length in shape:
        if set(map(type, level)) != _LIST or set(map(len, level)) != {length}:
            return None
        level = list(chain.from_iterable(level))
    return level


def _name_bad_element(value: Any, shape: tuple[int, ...], path: str) -> None:
    """The element-by-element walk, only to name what is wrong (a wrong length, a list, a string, a bool, a null)."""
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
    for i, v in enumerate(value):
        _name_bad_element(v, shape[1:], f"{path}[{i}]")
