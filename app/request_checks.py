"""Checks on the raw JSON of a request before the solver sees it: what JSON, the database or a float cannot hold.

Strings must be valid Unicode (no lone surrogates), free of control characters (NUL, which PostgreSQL
text cannot hold, and the other C0 controls but tab, newline and carriage return; names, which are
one-line labels in tables and files, not even those) and of bounded length; numbers finite and of a
size a float can hold, keys short, nesting shallow, free-form parts (``metadata``, ``source``, ...)
small, and ``name`` a string. Each refusal is an ``api.ProblemError`` naming the field.
"""

from __future__ import annotations

import json
import math
import re
from itertools import chain
from typing import Any

from solver import api

MAX_NAME_CHARS = 200
MAX_STRING_CHARS = 10_000
MAX_KEY_CHARS = 100
MAX_DEPTH = 12
#: The free-form parts of a problem, each at most this many bytes as JSON.
FREE_FORM_KEYS = ("metadata", "source", "gait_events", "description")
MAX_FREE_FORM_BYTES = 64 * 1024
#: Names whose length is limited to MAX_NAME_CHARS.
NAME_KEYS = ("name",)
#: Lists whose entries are names, checked as NAME_KEYS are: the problem's dof (coordinate) names.
NAME_ENTRY = re.compile(r"(?:^|\.)dofs\[\d+\]$")
#: Control characters refused in any text: C0 but tab, newline and carriage return (NUL included).
CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f]")
#: Control characters refused in names: every C0 character.
NAME_CONTROL = re.compile("[\x00-\x1f]")
#: A C0 character as multipart clients (browsers, httpx) send one in a file name: percent-encoded (HTML5).
ENCODED_CONTROL = re.compile("%([01][0-9A-Fa-f])")


_FLOAT = {float}
_LIST = {list}


def _finite_floats(value: list) -> bool:
    """Whether ``value``, a list nested to any depth, holds finite floats only at its leaves (their sum is inf or NaN
    if one is not, or if it overflows). Each level is looked at with ``map`` and ``chain``, with no Python loop per
    element: most of a problem is such arrays."""
    level = value
    while level and type(level[0]) is list:
        if set(map(type, level)) != _LIST:
            return False
        level = list(chain.from_iterable(level))
    return set(map(type, level)) <= _FLOAT and math.isfinite(sum(level, 0.0))


def shorten(text: str, limit: int = 80) -> str:
    """``text`` cut to ``limit`` characters (what an error may echo back)."""
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


def _join(path: str, key: str | int) -> str:
    """The field path of ``key`` under ``path`` (an empty top-level key is the problem itself)."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else (key or "problem")


def check_value(value: Any, path: str, depth: int = 0) -> None:
    """Raise ``api.ProblemError`` for the first value under ``path`` that JSON, the database or a float cannot hold."""
    if depth > MAX_DEPTH:
        raise api.ProblemError(path, f"is nested more than {MAX_DEPTH} levels deep")
    if isinstance(value, str):
        _check_string(value, path, name=is_name(path))
    elif isinstance(value, bool) or value is None:
        return
    elif isinstance(value, int):
        if abs(value) > 2**63:
            raise api.ProblemError(path, f"is an integer of {len(str(abs(value)))} digits; too large for a number here")
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise api.ProblemError(path, f"must be a finite number, got {value!r}")
    elif isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise api.ProblemError(path, "keys must be strings")
            _check_string(key, path or "problem", limit=MAX_KEY_CHARS, what="a key")
            check_value(item, _join(path, key), depth + 1)
    elif isinstance(value, list):
        if _finite_floats(value):
            return  # a row, matrix or deeper array of finite floats, checked without a path per element
        for index, item in enumerate(value):
            kind = type(item)
            if kind is float:  # most of a problem: checked here, its path made only for an error
                if not math.isfinite(item):
                    raise api.ProblemError(_join(path, index), f"must be a finite number, got {item!r}")
            elif kind is not int or abs(item) > 2**63:
                check_value(item, _join(path, index), depth + 1)


def is_name(path: str) -> bool:
    """Whether the string at ``path`` is a name (a ``name`` key or a dof name): one line of at most 200 characters."""
    return path.rsplit(".", 1)[-1] in NAME_KEYS or NAME_ENTRY.search(path) is not None


def check_text(text: str, field: str, name: bool = False) -> None:
    """Raise ``api.ProblemError`` on ``field`` for text a request may not carry (a form field, a file name)."""
    _check_string(text, field, name=name)


def check_file_name(file_name: str, field: str) -> None:
    """Raise ``api.ProblemError`` on ``field`` for an upload's file name that is not a name: too long, or holding a
    control character as is or as multipart clients encode one (``le\\x00g.osim`` arrives as ``le%00g.osim``)."""
    _check_string(file_name, field, name=True, what="the file name")
    encoded = ENCODED_CONTROL.search(file_name)
    if encoded:
        char = chr(int(encoded.group(1), 16))
        why = "PostgreSQL text cannot hold it" if char == "\x00" else "a name is one line of text"
        raise api.ProblemError(field, f"the file name {shorten(file_name)!r} holds the control character "
                                      f"U+{ord(char):04X} (sent as {encoded.group()}) at position "
                                      f"{encoded.start()}; {why}")


def _check_string(text: str, path: str, name: bool = False, limit: int | None = None, what: str = "text") -> None:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise api.ProblemError(path, f"{what} is not valid Unicode (a lone surrogate such as \\ud800)") from None
    limit = limit or (MAX_NAME_CHARS if name else MAX_STRING_CHARS)
    if len(text) > limit:
        raise api.ProblemError(path, f"{what} has {len(text)} characters; the limit is {limit}")
    control = (NAME_CONTROL if name else CONTROL).search(text)
    if control:
        char = control.group()
        why = "; PostgreSQL text cannot hold it" if char == "\x00" else "; a name is one line of text" \
            if char in "\t\n\r" else ""
        raise api.ProblemError(path, f"{what} holds the control character U+{ord(char):04X} at position "
                                     f"{control.start()}{why}")


def check_problem(problem: Any) -> None:
    """The request-level rules on a problem (before ``api.validate``)."""
    if not isinstance(problem, dict):
        return  # the solver says what a problem must be
    check_value(problem, "")
    if "name" in problem and not isinstance(problem["name"], str):
        raise api.ProblemError("name", f"must be a string, got {type(problem['name']).__name__}")
    angles = problem.get("joint_angles")
    if angles is not None and not _is_matrix(angles):
        # checked here because solver/plausibility.py reads it with np.asarray(dtype=float), which raises
        raise api.ProblemError("joint_angles", "must be a [N][D] list of lists of numbers (rad)")
    for key in FREE_FORM_KEYS:
        if key in problem:
            size = len(json.dumps(problem[key]))
            if size > MAX_FREE_FORM_BYTES:
                raise api.ProblemError(key, f"is {size} bytes as JSON; the limit is {MAX_FREE_FORM_BYTES}")


def _is_matrix(value: Any) -> bool:
    """A non-empty rectangular list of lists of numbers (not booleans)."""
    if not isinstance(value, list) or not value or not all(isinstance(row, list) for row in value):
        return False
    width = len(value[0])
    return all(len(row) == width and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in row)
               for row in value)
