"""EMG and ultrasound files (.sto/.mot) read into a problem's ``emg`` and ``ultrasound`` blocks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from solver import api

PROBLEM = api.example(n_frames=21, muscles=3)
MUSCLES = [m["name"] for m in PROBLEM["muscles"]]


def _attached(tmp_path: Path, **kwargs) -> dict:
    return api.attach_measurements({**PROBLEM, "muscles": PROBLEM["muscles"]}, **kwargs)


def test_ultrasound_in_mm_becomes_metres_and_the_problem_accepts_it(tmp_path: Path) -> None:
    path = tmp_path / "us.sto"
    t = np.linspace(PROBLEM["time"][0], PROBLEM["time"][-1], 7)
    api.write_sto(path, t, {"probe": 40 + np.arange(7.0)})
    problem = _attached(tmp_path, ultrasound=path, us_map=[f"probe={MUSCLES[1]}"], us_unit="mm")
    block = problem["ultrasound"]
    assert block["muscles"] == [MUSCLES[1]] and block["unit"] == "m"
    np.testing.assert_allclose(np.asarray(block["fiber_lengths"])[:, 0], (40 + np.arange(7.0)) / 1000)
    data, _settings = api.validate(problem, "static")
    assert data.ultrasound is not None


def test_one_emg_channel_may_drive_several_muscles(tmp_path: Path) -> None:
    path = tmp_path / "emg.mot"
    api.write_sto(path, PROBLEM["time"][:3], {"QUAD": [0.1, 0.3, 0.2]})
    problem = _attached(tmp_path, emg=path, emg_map=[f"QUAD={MUSCLES[0]}+{MUSCLES[2]}"])
    assert problem["emg"]["muscles"] == {"QUAD": [MUSCLES[0], MUSCLES[2]]}
    data, _settings = api.validate(problem, "static")
    at = data.emg.at(data.muscle_names, np.asarray(PROBLEM["time"][:3]), False, 0.0)
    np.testing.assert_allclose(at[:, 0], at[:, 2])
    np.testing.assert_allclose(at[:, 0], [0.1, 0.3, 0.2])


@pytest.mark.parametrize("kwargs, field, words", [
    ({"us_unit": "m", "columns": {"probe": [45.0, 46.0]}, "us_map": ["probe=X"]}, "us_unit", "mm?"),
    ({"us_unit": "mm", "columns": {"probe": [45.0, 46.0]}, "us_map": ["other=X"]}, "us_map", "not a column"),
    ({"us_unit": "mm", "columns": {"probe": [45.0, 46.0]}}, "us", "named as a muscle"),
    ({"us_unit": "in", "columns": {"probe": [45.0, 46.0]}}, "us_unit", "one of m, mm, cm"),
    ({"us_unit": "mm", "columns": {"probe": [45.0, 46.0]}, "us_map": ["probe=A+B"]}, "us_map", "one muscle"),
])
def test_a_bad_ultrasound_file_names_the_flag(tmp_path: Path, kwargs, field, words) -> None:
    path = tmp_path / "us.sto"
    columns = kwargs.pop("columns")
    api.write_sto(path, PROBLEM["time"][:2], columns)
    us_map = [m.replace("X", MUSCLES[0]) for m in kwargs.pop("us_map", [])]
    with pytest.raises(api.ProblemError) as error:
        _attached(tmp_path, ultrasound=path, us_map=us_map, **kwargs)
    assert error.value.field == field and words in error.value.reason, error.value


def test_a_map_without_its_file_is_refused() -> None:
    with pytest.raises(api.ProblemError) as error:
        api.check_map([], ["probe=vasti"], has_emg=False, has_us=False)
    assert error.value.field == "us_map" and "ultrasound file" in error.value.reason
