"""Static figures (app.figures, `mrs plot`, GET /jobs/{id}/figure.svg): every kind drawn as SVG and checked as XML
(axis labels as text, one curve per muscle, overlays and events), the muscle grouping against a direct argmax."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from app import figures
from app.cli import plot as plot_cli
from solver import api

from shared_data import load_shared, needs_shared_data

pytestmark = pytest.mark.skipif(not figures.available(),
                                reason="matplotlib is not installed (pip install '.[figures]')")

SVG = "{http://www.w3.org/2000/svg}"
#: Each kind's y label (with its unit) and the id prefix of its one curve per muscle (or per dof).
EXPECTED = {"activations": ("activation (0-1)", "activation-"), "forces": ("force (N)", "force-"),
            "emg": ("excitation, s·EMG (0-1)", "emg-"), "fiber-lengths": ("fiber length / optimal (-)", "fiber-"),
            "reserves": ("torque (N·m)", "reserve-"), "metabolics": ("metabolic rate (W)", "rate-bhargava2004-"),
            "joint-loads": ("force on the child body, child frame (body weights)", "magnitude-")}
#: Kinds whose data only some results have (joint loads: OpenSim imports with ground reactions).
OPTIONAL_DATA = ("joint-loads",)


def _svg(content: bytes) -> tuple[list[str], list[str]]:
    """The SVG's text strings and group ids (it must parse as XML)."""
    root = ET.fromstring(content)
    texts = ["".join(t.itertext()).strip() for t in root.iter(f"{SVG}text")]
    ids = [g.get("id") for g in root.iter(f"{SVG}g") if g.get("id")]
    return texts, ids


def _walk() -> tuple[api.GaitData, api.Result]:
    problem = api.example("synthetic-subject-walk")
    problem["gait_events"] = {"right_heel_strike": [0.0, 1.1], "right_toe_off": 0.66}
    data = api.GaitData.from_dict(problem)
    return data, api.solve(data, "static", {"emg_weight": 1.0})


@pytest.fixture(scope="module")
def walk() -> tuple[api.GaitData, api.Result]:
    return _walk()


@pytest.mark.parametrize("kind", figures.KINDS)
def test_every_kind_of_the_synthetic_walk_is_an_svg_with_labels_curves_and_events(walk, kind: str) -> None:
    data, result = walk
    if kind in OPTIONAL_DATA:
        with pytest.raises(figures.NoFigureData, match="no joint_loads"):
            figures.figure_spec(result, data, kind)
        return
    texts, ids = _svg(figures.render(result, data, kind, "svg"))
    ylabel, prefix = EXPECTED[kind]
    assert "time (s)" in texts and ylabel in texts
    names = result.dofs if kind == "reserves" else result.muscles
    if kind == "emg":  # every muscle of this example has an EMG channel
        assert set(data.emg.channel_of()) == set(result.muscles)
    assert sorted(i for i in ids if i.startswith(prefix)) == sorted(prefix + n for n in names)
    assert any(i.startswith("event-") for i in ids) and "right_toe_off" in texts
    if kind == "fiber-lengths":  # the measured muscles' ultrasound, and nothing for the others
        assert sorted(i for i in ids if i.startswith("ultrasound-")) == ["ultrasound-gastroc_r", "ultrasound-soleus_r"]
    if kind == "reserves":
        assert sorted(i for i in ids if i.startswith("id-")) == sorted("id-" + d for d in result.dofs)
    if kind == "metabolics":  # the total first, then every muscle under its dof
        assert "total-bhargava2004" in ids and "all muscles" in texts
    headings = [t for t in texts if t.startswith("crossing ")]
    assert headings == ([] if kind == "reserves" else [f"crossing {d}" for d in result.dofs])


def test_the_scaled_emg_curve_is_the_emg_as_solved_times_its_scale(walk) -> None:
    data, result = walk
    spec = figures.figure_spec(result, data, "emg")
    line = next(li for g in spec.groups for p in g.panels for li in p.lines if li.gid == "emg-soleus_r")
    scale = result.extra["emg_scales"]["soleus_r"]
    channel = data.emg.channel_of()["soleus_r"]
    raw = np.interp(result.time, data.emg.time, np.clip(data.emg.values[:, data.emg.channels.index(channel)], 0, None))
    assert np.allclose(line.y, scale * raw, rtol=1e-12, atol=1e-12)


def test_each_muscle_is_grouped_under_the_dof_of_its_largest_moment_arm(walk) -> None:
    data, result = walk
    groups = figures.series.muscle_groups(result, data)
    placed = {result.muscles[j]: dof for dof, members in groups for j in members}
    assert sorted(placed) == sorted(result.muscles)
    for m, name in enumerate(data.muscle_names):
        peaks = np.abs(data.moment_arms[:, :, m]).max(axis=0)
        assert placed[name] == data.dofs[int(np.argmax(peaks))]
    assert placed["rect_fem_r"] in ("hip_flexion_r", "knee_angle_r")  # biarticular: one group, not two


def test_the_metabolic_total_is_the_sum_of_the_muscles_rates_and_per_kg_with_a_body_mass(walk) -> None:
    data, result = walk
    spec = figures.figure_spec(result, data, "metabolics")
    lines = {li.gid: li.y for g in spec.groups for p in g.panels for li in p.lines}
    muscles = sum(lines[f"rate-bhargava2004-{m}"] for m in result.muscles)
    assert np.allclose(lines["total-bhargava2004"], muscles, rtol=1e-12)
    heavy = api.solve(data, "static", {"emg_weight": 1.0, "body_mass": 70.0,
                                       "metabolics": ["bhargava2004", "umberger2010"]})
    spec = figures.figure_spec(heavy, data, "metabolics")
    totals = {li.gid: li.y for li in spec.groups[0].panels[0].lines}
    assert sorted(totals) == ["total-bhargava2004", "total-umberger2010"] and spec.ylabel.endswith("total W/kg)")
    per_muscle = {li.gid: li.y for g in spec.groups[1:] for p in g.panels for li in p.lines}
    assert np.allclose(totals["total-umberger2010"] * 70.0,
                       sum(per_muscle[f"rate-umberger2010-{m}"] for m in heavy.muscles), rtol=1e-12)


def test_a_joint_loads_figure_draws_each_joint_in_body_weights(walk) -> None:
    import dataclasses

    data, result = walk
    time = result.time.tolist()
    force = np.column_stack([np.sin(result.time), 2.0 + np.cos(result.time), 0.1 * result.time])
    block = {"time": time, "frame": "child", "body_weight": 700.0, "joints": {"knee_r": {
        "force_bw": force.tolist(), "force_magnitude_bw": np.linalg.norm(force, axis=1).tolist()}}}
    loaded = dataclasses.replace(result, extra={**result.extra, "joint_loads": block})
    texts, ids = _svg(figures.render(loaded, data, "joint-loads", "svg"))
    assert {"magnitude-knee_r", "fx-knee_r", "fy-knee_r", "fz-knee_r"} <= set(ids) and "knee_r" in texts
    spec = figures.figure_spec(loaded, data, "joint-loads")
    lines = {li.gid: li.y for li in spec.groups[0].panels[0].lines}
    assert np.allclose(lines["magnitude-knee_r"], np.sqrt(lines["fx-knee_r"] ** 2 + lines["fy-knee_r"] ** 2
                                                   + lines["fz-knee_r"] ** 2))


def test_a_dynamic_result_shows_excitations_with_the_activations() -> None:
    problem = api.example("synthetic-leg")
    result = api.solve(problem, "tendon-force-implicit", {"mesh_intervals": 20})
    texts, ids = _svg(figures.render(result, api.GaitData.from_dict(problem), "activations", "svg"))
    assert sorted(i for i in ids if i.startswith("excitation-")) == sorted("excitation-" + m for m in result.muscles)
    assert "excitation" in texts and "activation" in texts  # the legend


def test_a_kind_without_data_is_refused_with_what_is_missing() -> None:
    problem = api.example("synthetic-leg")
    result = api.solve(problem, "static")
    with pytest.raises(figures.NoFigureData, match="no EMG"):
        figures.figure_spec(result, api.GaitData.from_dict(problem), "emg")
    without_problem = figures.figure_spec(result, None, "fiber-lengths")  # in m, all muscles in one group
    assert without_problem.ylabel == "fiber length (m)" and [g.heading for g in without_problem.groups] == ["muscles"]


def test_the_cli_kinds_are_the_figure_kinds() -> None:
    assert plot_cli.KINDS == figures.KINDS and plot_cli.FORMATS == figures.FORMATS


def _mrs(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=cwd, capture_output=True, text=True)


def test_mrs_plot_writes_svg_pdf_and_png_and_refuses_bad_input_in_one_line(tmp_path: Path, walk) -> None:
    data, result = walk
    import json

    (tmp_path / "r.json").write_text(json.dumps(result.to_dict()))
    (tmp_path / "p.json").write_text(json.dumps(api.example("synthetic-subject-walk")))
    magic = {"svg": b"<?xml", "pdf": b"%PDF", "png": b"\x89PNG"}
    for fmt, start in magic.items():
        done = _mrs("plot", "r.json", "--problem", "p.json", "--kind", "forces", "-o", f"f.{fmt}", cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert (tmp_path / f"f.{fmt}").read_bytes().startswith(start)
    for args, message in ((["-o", "f.jpg"], "suffix must be .svg, .pdf or .png"),
                          (["--kind", "emg", "-o", "f.svg"], "--kind emg: the problem has no EMG"),
                          (["--problem", "missing.json", "-o", "f.svg"], "cannot read problem file")):
        done = _mrs("plot", "r.json", *args, cwd=tmp_path)
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and message in done.stderr, done.stderr


def test_mrs_help_does_not_load_matplotlib() -> None:
    code = ("import sys; from app.cli import build_parser; build_parser(); "
            "print('matplotlib' in sys.modules, 'numpy' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split()[0] == "False"


@pytest.mark.slow
@needs_shared_data[0]
@needs_shared_data[1]
def test_every_kind_of_gait2392_walk_is_an_svg_with_one_curve_per_muscle() -> None:
    problem = load_shared("gait2392_walk_r.json")
    data = api.GaitData.from_dict(problem)
    result = api.solve(data, "static")
    assert len(result.muscles) == 43
    for kind in figures.KINDS:
        if kind in ("emg", *OPTIONAL_DATA):  # this file has no EMG; a static solve of a file, no joint loads
            with pytest.raises(figures.NoFigureData):
                figures.render(result, data, kind)
            continue
        texts, ids = _svg(figures.render(result, data, kind, "svg"))
        ylabel, prefix = EXPECTED[kind]
        names = result.dofs if kind == "reserves" else result.muscles
        assert "time (s)" in texts and ylabel in texts
        assert sorted(i for i in ids if i.startswith(prefix)) == sorted(prefix + n for n in names), kind
        assert set(texts) >= set(names)  # every panel titled


def test_the_figure_route_answers_svg_404_409_422_and_501(sqlite_url: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from fastapi.testclient import TestClient

    from app.config import Settings
    from app.http.main import create_app
    from app.store.models import JobStatus

    problem = api.example("synthetic-leg")
    with TestClient(create_app(Settings(database_url=sqlite_url))) as client:
        job = client.post("/jobs", json={"problem": problem, "method": "static"}).json()
        url = f"/jobs/{job['id']}/figure.svg"
        assert client.get(url).status_code == 409  # queued: no result yet
        queue = client.app.state.queue
        claim = queue.claim_next("test-worker", 30.0)
        assert queue.finish(claim, "test-worker", JobStatus.succeeded, api.solve(problem, "static").to_dict(), None)
        answer = client.get(url, params={"kind": "forces"})
        assert answer.status_code == 200 and answer.headers["content-type"] == "image/svg+xml"
        texts, ids = _svg(answer.content)
        assert "force (N)" in texts and len([i for i in ids if i.startswith("force-")]) == len(problem["muscles"])
        assert client.get(url, params={"kind": "forces"}).content == answer.content  # cached, same bytes
        emg = client.get(url, params={"kind": "emg"})
        assert emg.status_code == 409 and "no EMG" in emg.json()["detail"]
        bad = client.get(url, params={"kind": "torques"})
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["query", "kind"]
        assert client.get("/jobs/nope/figure.svg").status_code == 404
        monkeypatch.setattr(figures, "available", lambda: False)
        missing = client.get(url, params={"kind": "reserves"})
        assert missing.status_code == 501 and "figures extra" in missing.json()["detail"]
