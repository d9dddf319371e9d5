"""The problem's optional ``ultrasound`` block from an OpenSim Storage file (``.mot``/``.sto``) of fiber lengths.

One column per measured muscle (named as the muscle, or mapped with ``COLUMN=MUSCLE``), in m or mm;
the block keeps the measurement's own sampling and is stored in m (``GaitData`` checks it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..model.problem import ProblemError
from .emg import mapped_columns
from .sto import read_sto

#: Metres per unit of a fiber-length file.
UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}


def ultrasound_block(path: str | Path, muscles: Sequence[str], mapping: Mapping[str, str] | None = None,
                     unit: str = "m") -> dict[str, Any]:
    """The ``ultrasound`` block of a file: the mapped columns, or without a mapping every column named as a muscle."""
    if unit not in UNITS:
        raise ProblemError("us_unit", f"must be one of {', '.join(UNITS)}, got {unit!r}")
    labels, time, values, _header = read_sto(path, "us")
    name = Path(path).name
    chosen = mapped_columns(path, labels, muscles, mapping, "us", "column")
    lengths = values[:, [labels.index(c) for c in chosen]] * UNITS[unit]
    finite = lengths[np.isfinite(lengths)]
    if finite.size and np.median(finite) > 0.5:
        raise ProblemError("us_unit", f"the fiber lengths of {name} have a median of {np.median(finite):.3g} m, "
                                      "longer than any muscle fiber: give their unit (mm?)")
    return {"time": time.tolist(), "muscles": list(chosen.values()), "fiber_lengths": lengths.tolist(), "unit": "m",
            "source": name}
