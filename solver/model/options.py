"""How an option is declared and checked: one dataclass field per option, with its spec in the field's metadata.

A settings class (see :mod:`solver.model.settings`) declares each option once with :func:`option`:
its default, kind, allowed values and help. :func:`from_options` checks raw options (a JSON object)
into such a frozen dataclass, naming ``options.<key>`` in every :class:`ProblemError`;
:func:`describe` lists the declared options as plain data for ``GET /methods`` and the CLI's flags.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from typing import Any, Mapping, TypeVar

from .errors import ProblemError

#: The kinds an option can have; ``optional-`` also admits None (JSON null). ``choice-list``: a list of its
#: choices (``["none"]`` or ``[]`` for none; kept as a tuple); ``name-list``: a list of unique names (a tuple);
#: ``name-map``: ``{name: number}`` within minimum and maximum (kept as sorted (name, value) pairs).
KINDS = ("int", "float", "bool", "choice", "optional-int", "optional-float", "choice-list", "name-list", "name-map")
#: Choice-list values that stand for the empty list.
NONE_CHOICE = "none"
#: At most this many entries in a list or map option.
MAX_ENTRIES = 1000

T = TypeVar("T")


@dataclass(frozen=True)
class OptionSpec:
    """One option: its default, its kind and what values it may take."""

    default: Any
    kind: str
    choices: tuple[Any, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    help: str = ""

    def describe(self) -> dict[str, Any]:
        """The spec as plain data (``GET /methods``)."""
        default = (dict(self.default) if self.kind == "name-map" else list(self.default)
                   if self.kind.endswith("-list") else self.default)
        out: dict[str, Any] = {"default": default, "kind": self.kind}
        if self.choices:
            out["choices"] = list(self.choices)
        if self.minimum is not None:
            out["minimum"] = self.minimum
        if self.maximum is not None:
            out["maximum"] = self.maximum
        out["help"] = self.help
        return out


def option(default: Any, kind: str, *, choices: tuple[Any, ...] = (), minimum: float | None = None,
           maximum: float | None = None, help: str = "") -> Any:
    """A dataclass field that is an option (the field's default is the option's default)."""
    assert kind in KINDS, kind
    spec = OptionSpec(default, kind, tuple(choices), minimum, maximum, help)
    return dataclasses.field(default=default, metadata={"option": spec})


def specs(cls: type) -> dict[str, OptionSpec]:
    """The options a settings class declares: its own first, then those of its bases (most derived spec wins)."""
    declared = {f.name: f.metadata["option"] for f in dataclasses.fields(cls) if "option" in f.metadata}
    order = [name for klass in cls.__mro__ for name in klass.__dict__.get("__annotations__", {}) if name in declared]
    return {name: declared[name] for name in dict.fromkeys(order)}


def _check_list(field: str, spec: OptionSpec, value: Any) -> tuple[Any, ...]:
    """A ``choice-list`` or ``name-list`` value as a tuple of unique strings."""
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, (list, tuple)) or len(value) > MAX_ENTRIES:
        raise ProblemError(field, f"must be a list of names (at most {MAX_ENTRIES}), got {value!r}"[:300])
    for i, item in enumerate(value):
        if not isinstance(item, str) or not item.strip():
            raise ProblemError(f"{field}[{i}]", "must be a non-empty string")
        if spec.kind == "choice-list" and item not in spec.choices + (NONE_CHOICE,):
            raise ProblemError(f"{field}[{i}]", f"must be one of {', '.join(spec.choices + (NONE_CHOICE,))}; "
                                                f"got {item!r}")
    if len(set(value)) != len(value):
        raise ProblemError(field, "names an entry twice")
    if spec.kind == "choice-list" and NONE_CHOICE in value:
        if len(value) > 1:
            raise ProblemError(field, f"{NONE_CHOICE!r} cannot be combined with other entries")
        return ()
    return tuple(value)


def _check_map(field: str, spec: OptionSpec, value: Any) -> tuple[tuple[str, float], ...]:
    """A ``name-map`` value as sorted (name, number) pairs, each number within the spec's bounds."""
    if isinstance(value, (list, tuple)) and all(isinstance(p, (list, tuple)) and len(p) == 2 for p in value):
        value = dict(value)
    if not isinstance(value, Mapping) or len(value) > MAX_ENTRIES:
        raise ProblemError(field, f"must be an object {{name: number}} (at most {MAX_ENTRIES} entries)")
    number_spec = dataclasses.replace(spec, kind="float")
    pairs = []
    for name, number in value.items():
        if not isinstance(name, str) or not name.strip():
            raise ProblemError(field, "keys must be non-empty names")
        pairs.append((name, check_value(f"{key_of(field)}.{name}", number_spec, number)))
    return tuple(sorted(pairs))


def key_of(field: str) -> str:
    """The option key of an ``options.<key>`` field name."""
    return field.removeprefix("options.")


def check_value(key: str, spec: OptionSpec, value: Any) -> Any:
    """``value`` checked against ``spec`` and converted to its kind (int or float); ProblemError otherwise."""
    field = f"options.{key}"
    kind = spec.kind
    if kind in ("choice-list", "name-list"):
        return _check_list(field, spec, value)
    if kind == "name-map":
        return _check_map(field, spec, value)
    if kind.startswith("optional-"):
        if value is None:
            return None
        kind = kind.removeprefix("optional-")
    if kind == "choice":
        if value not in spec.choices:
            raise ProblemError(field, f"must be one of {', '.join(map(str, spec.choices))}; got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ProblemError(field, f"must be true or false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProblemError(field, f"must be a number, got {value!r}")
    if kind == "int":
        if isinstance(value, float) and not value.is_integer():
            raise ProblemError(field, f"must be a whole number, got {value!r}")
        value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise ProblemError(field, "must be a finite number")
    if spec.minimum is not None and value < spec.minimum:
        raise ProblemError(field, f"must be at least {spec.minimum:g}, got {value:g}")
    if spec.maximum is not None and value > spec.maximum:
        raise ProblemError(field, f"must be at most {spec.maximum:g}, got {value:g}")
    return value


def from_options(cls: type[T], options: Mapping[str, Any] | None, owner: str, **fixed: Any) -> T:
    """An instance of ``cls`` from raw options: defaults filled in, every value checked, unknown keys refused.

    ``owner`` names the method in the error for an unknown key; ``fixed`` sets fields that are not options.
    """
    if options is not None and not isinstance(options, Mapping):
        raise ProblemError("options", "must be an object")
    given = dict(options or {})
    declared = specs(cls)
    for key in given:
        if key not in declared:
            hint = difflib.get_close_matches(str(key), declared, n=1)
            raise ProblemError(f"options.{key}", f"is not an option of {owner!r}"
                               + (f" (did you mean {hint[0]!r}?)" if hint else "")
                               + f"; known options: {', '.join(sorted(declared))}")
    values = {key: check_value(key, spec, given.get(key, spec.default)) for key, spec in declared.items()}
    return cls(**fixed, **values)


def to_options(settings: Any) -> dict[str, Any]:
    """The option fields of a settings instance as a JSON-ready dict (what results report as ``settings``)."""
    out = {}
    for key, spec in specs(type(settings)).items():
        value = getattr(settings, key)
        out[key] = (dict(value) if spec.kind == "name-map" else list(value) if spec.kind.endswith("-list")
                    else value)
    return out


def describe(cls: type) -> dict[str, dict[str, Any]]:
    """Every option of a settings class as plain data."""
    return {key: spec.describe() for key, spec in specs(cls).items()}
