"""The problem's optional ``emg`` block from an OpenSim Storage file (``.mot``/``.sto``) of EMG envelopes.

The block keeps the EMG at its own sampling (``time``), one row per sample and one column per
``channels`` entry, and ``muscles`` maps each channel to the muscle it measures; ``GaitData`` checks it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from ..model.problem import ProblemError
from .sto import read_sto


def parse_mapping(items: Sequence[str]) -> dict[str, str]:
    """``CHANNEL=MUSCLE`` strings as a dict (ProblemError on ``emg_map`` for a malformed one)."""
    mapping: dict[str, str] = {}
    for item in items:
        channel, sep, muscle = item.partition("=")
        if not sep or not channel.strip() or not muscle.strip():
            raise ProblemError("emg_map", f"{item!r}: expected CHANNEL=MUSCLE")
        mapping[channel.strip()] = muscle.strip()
    return mapping


def emg_block(path: str | Path, muscles: Sequence[str], mapping: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The ``emg`` block of a file: the mapped channels, or without a mapping every column named as a muscle."""
    labels, time, values, _header = read_sto(path)
    if mapping:
        missing = [c for c in mapping if c not in labels]
        if missing:
            raise ProblemError("emg_map", f"channel {missing[0]!r} is not a column of {Path(path).name} "
                                          f"(columns: {', '.join(labels)})")
        chosen = dict(mapping)
    else:
        chosen = {label: label for label in labels if label in set(muscles)}
        if not chosen:
            raise ProblemError("emg", f"no column of {Path(path).name} is named as a muscle of the problem; "
                                      "map the channels with CHANNEL=MUSCLE")
    columns = [labels.index(c) for c in chosen]
    return {"time": time.tolist(), "channels": list(chosen), "values": values[:, columns].tolist(),
            "muscles": chosen, "source": Path(path).name}
