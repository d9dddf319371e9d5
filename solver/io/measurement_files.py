"""EMG and ultrasound files attached to an imported problem (``mrs import --emg/--us``, the import route)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from ..model.errors import ProblemError
from .emg import emg_block, parse_mapping
from .ultrasound import ultrasound_block


def attach_measurements(problem: dict[str, Any], emg: str | Path | None = None, emg_map: Sequence[str] = (),
                        ultrasound: str | Path | None = None, us_map: Sequence[str] = (), us_unit: str = "m"
                        ) -> dict[str, Any]:
    """The problem with the ``emg`` and ``ultrasound`` blocks of these files (ProblemError naming the flag)."""
    muscles = [m["name"] for m in problem["muscles"]]
    if emg is not None:
        problem["emg"] = emg_block(emg, muscles, parse_mapping(emg_map))
    if ultrasound is not None:
        mapping = parse_mapping(us_map, "us_map")
        if any(isinstance(m, list) for m in mapping.values()):
            raise ProblemError("us_map", "a fiber-length column measures one muscle")
        problem["ultrasound"] = ultrasound_block(ultrasound, muscles, mapping, us_unit)  # type: ignore[arg-type]
    return problem


def check_map(emg_map: Sequence[str], us_map: Sequence[str], has_emg: bool, has_us: bool) -> None:
    """The mappings parse and come with their files (ProblemError naming the flag)."""
    if emg_map and not has_emg:
        raise ProblemError("emg_map", "needs the emg file (mrs import --emg, the emg upload)")
    if us_map and not has_us:
        raise ProblemError("us_map", "needs the ultrasound file (mrs import --us, the ultrasound upload)")
    parse_mapping(emg_map)
    parse_mapping(us_map, "us_map")
