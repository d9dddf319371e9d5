"""`mrs calibrate`: the synthetic subject's calibration from the command line, its validation, its errors,
and the calibrated OpenSim model it writes."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from solver.examples import subject
from solver.io.opensim_model import tendon_strain_at_one_norm_force
from solver.model.muscle import tendon_force_length

from shared_data import SHARED_DATA

MODEL = SHARED_DATA.parent / "opensim" / "Models" / "Gait10dof18musc" / "subject01.osim"
HAS_OPENSIM = importlib.util.find_spec("opensim") is not None


def _mrs(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600, check=False)


def _muscle_values(path: Path, name: str) -> dict[str, float]:
    """A muscle's optimal fiber length, tendon slack length and tendon strain at Fmax, read from the XML."""
    muscle = next(e for e in ET.parse(path).getroot().iter() if e.get("name") == name)
    return {tag: float(next(muscle.iter(tag)).text) for tag in
            ("optimal_fiber_length", "tendon_slack_length", "strain_at_one_norm_force")
            if next(muscle.iter(tag), None) is not None}


def test_the_tendon_strain_written_for_a_stiffness_is_where_its_curve_reaches_fmax() -> None:
    for stiffness in (15.0, 35.0, 60.0):
        strain = tendon_strain_at_one_norm_force(stiffness)
        assert float(tendon_force_length(1.0 + strain, stiffness)) == pytest.approx(1.0, abs=1e-12)
    assert tendon_strain_at_one_norm_force(35.0) == pytest.approx(0.0471, abs=1e-4)


@pytest.mark.slow
def test_mrs_calibrate_writes_the_calibration_its_validation_and_a_calibrated_model(tmp_path: Path) -> None:
    request = tmp_path / "request.json"
    request.write_text(json.dumps(subject.make_request(n_frames=41)))
    out = tmp_path / "calibration.json"
    args = ["calibrate", str(request), "-o", str(out), "--validate"]
    writes_model = MODEL.is_file() and HAS_OPENSIM
    if writes_model:
        args += ["--write-osim", str(MODEL)]
    done = _mrs(*args, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "gastroc_r      optimal_fiber_length" in done.stdout and "validation (calibration)" in done.stdout
    calibration = json.loads(out.read_text())
    assert calibration["converged"] and len(calibration["validation"]) == 2
    for parameter, true in subject.TRUE_SCALES["soleus_r"].items():
        assert calibration["parameters"]["soleus_r"][parameter]["scale"] == pytest.approx(true, rel=0.02)
    if not writes_model:
        pytest.skip(f"the OpenSim model is not at {MODEL} or the opensim extra is missing: no model written")
    written = tmp_path / "subject01_calibrated.osim"
    assert f"wrote {written}" in done.stdout
    before, after = _muscle_values(MODEL, "soleus_r"), _muscle_values(written, "soleus_r")
    estimated = calibration["parameters"]["soleus_r"]
    assert after["optimal_fiber_length"] == pytest.approx(estimated["optimal_fiber_length"]["value"], rel=1e-12)
    assert after["tendon_slack_length"] == pytest.approx(estimated["tendon_slack_length"]["value"], rel=1e-12)
    assert after["strain_at_one_norm_force"] == pytest.approx(
        tendon_strain_at_one_norm_force(estimated["tendon_stiffness"]["value"]), rel=1e-12)
    assert _muscle_values(written, "vasti_r") == _muscle_values(MODEL, "vasti_r") and before != after


def test_a_bad_request_is_one_line_naming_the_field_and_exits_2(tmp_path: Path) -> None:
    raw = subject.make_request(n_frames=11)
    raw["estimate"]["optimal_fiber_length"]["muscles"] = ["soleus"]
    request = tmp_path / "request.json"
    request.write_text(json.dumps(raw))
    done = _mrs("calibrate", str(request), cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == (f"error: {request}: estimate.optimal_fiber_length.muscles[0]: 'soleus' is not a "
                                   "muscle of the trials; did you mean 'soleus_r'?")
    missing = _mrs("calibrate", str(tmp_path / "none.json"), cwd=tmp_path)
    assert missing.returncode == 2 and missing.stderr.startswith("error: cannot read problem file")
