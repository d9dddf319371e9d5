"""examples/client.ipynb runs end to end (nbclient, a real kernel) against a real `mrs serve` with one worker."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

from harness import ServiceProcess

pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    any(importlib.util.find_spec(m) is None for m in ("nbclient", "nbformat", "ipykernel")),
    reason="nbclient, nbformat and ipykernel are not installed (pip install -e '.[test]')")]

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "client.ipynb"


def test_the_client_notebook_runs_against_a_local_service(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import nbclient
    import nbformat

    monkeypatch.setenv("MRS_SERVER", "")
    monkeypatch.delenv("MRS_API_KEY", raising=False)
    # the kernel runs this interpreter's `mrs`, and imports the code under test
    monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    root = str(NOTEBOOK.parents[1])
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
    with ServiceProcess(f"sqlite:///{tmp_path / 'mrs.db'}", tmp_path / "serve.log", workers=1) as service:
        monkeypatch.setenv("MRS_SERVER", service.url)
        notebook = nbformat.read(NOTEBOOK, as_version=4)
        nbclient.NotebookClient(notebook, timeout=300, kernel_name="python3",
                                resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = "\n".join(str(o.get("text", "")) + str(o.get("data", {}).get("text/plain", ""))
                        for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs)
    assert "largest torque error" in outputs and "3/3 finished" in outputs
    assert "trials.csv" in outputs and (tmp_path / "study" / "trials.csv").is_file()
    assert not any(o.get("output_type") == "error" for cell in notebook.cells if cell.cell_type == "code"
                   for o in cell.outputs)
