"""The problem's optional ``emg`` block from an OpenSim Storage file (``.mot``/``.sto``) of EMG envelopes.

The block keeps the EMG at its own sampling (``time``), one row per sample and one column per
``channels`` entry, and ``muscles`` maps each channel to the muscle it measures; ``GaitData`` checks it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from ..model.problem import ProblemError
from .sto import read_sto


def parse_mapping(items: Sequence[str], field: str = "emg_map") -> dict[str, str | list[str]]:
    """``CHANNEL=MUSCLE`` strings as a dict; ``CHANNEL=M1+M2`` drives several muscles with one channel (as
    MRS's EMG_MuscleCopies). ProblemError on ``field`` for a malformed one."""
    mapping: dict[str, str | list[str]] = {}
    for item in items:
        channel, sep, muscle = item.partition("=")
        muscles = [m.strip() for m in muscle.split("+")]
        if not sep or not channel.strip() or not all(muscles):
            raise ProblemError(field, f"{item!r}: expected CHANNEL=MUSCLE (or CHANNEL=MUSCLE+MUSCLE)")
        mapping[channel.strip()] = muscles[0] if len(muscles) == 1 else muscles
    return mapping


def mapped_columns(path: str | Path, labels: Sequence[str], muscles: Sequence[str], mapping: Mapping[str, Any] | None,
                   flag: str, what: str) -> dict[str, Any]:
    """column -> muscle(s) of a measurement file: the mapping (every column must exist), or without one every
    column named as a muscle; ProblemError naming ``{flag}_map`` or ``flag``."""
    name = Path(path).name
    if mapping:
        missing = [c for c in mapping if c not in labels]
        if missing:
            raise ProblemError(f"{flag}_map", f"{what} {missing[0]!r} is not a column of {name} "
                                              f"(columns: {', '.join(labels)})")
        return dict(mapping)
    chosen = {label: label for label in labels if label in set(muscles)}
    if not chosen:
        raise ProblemError(flag, f"no column of {name} is named as a muscle of the problem; map each {what} with "
                                 f"{what.upper()}=MUSCLE")
    return chosen


def emg_block(path: str | Path, muscles: Sequence[str], mapping: Mapping[str, str | list[str]] | None = None
              ) -> dict[str, Any]:
    """The ``emg`` block of a file: the mapped channels, or without a mapping every column named as a muscle."""
    labels, time, values, _header = read_sto(path, "emg")
    chosen = mapped_columns(path, labels, muscles, mapping, "emg", "channel")
    columns = [labels.index(c) for c in chosen]
    return {"time": time.tolist(), "channels": list(chosen), "values": values[:, columns].tolist(),
            "muscles": chosen, "source": Path(path).name}
