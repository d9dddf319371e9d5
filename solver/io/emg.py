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


def emg_block(path: str | Path, muscles: Sequence[str], mapping: Mapping[str, str | list[str]] | None = None
              ) -> dict[str, Any]:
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
