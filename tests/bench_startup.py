"""Start-up of the ``mrs`` command (a script, not a test): ``python tests/bench_startup.py [--repeats N]``.

Prints, as medians over N runs of fresh processes: the wall time of ``mrs --help``; for ``mrs solve`` on
a small shipped example, the time from process start until the solver is entered (arguments parsed, the
problem read and validated) and the time the first solve then spends loading the numerical libraries;
and ``import solver.api`` alone. The start of ``mrs solve``'s solve is taken from an environment probe
(``MRS_STARTUP_PROBE``) that prints the process's age when ``api.solve_checked`` is called.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROBE = """
import os, sys, time
from solver import api
_solve = api.solve_checked
def probed(*args, **kwargs):
    print(f"probe solve-start {time.time() - float(os.environ['MRS_PROCESS_START']):.4f}", file=sys.stderr)
    started = time.perf_counter()
    from solver import methods
    methods.preload()
    print(f"probe numerics-import {time.perf_counter() - started:.4f}", file=sys.stderr)
    return _solve(*args, **kwargs)
api.solve_checked = probed
"""


def _run(args: list[str], env: dict[str, str] | None = None) -> tuple[float, str]:
    started = time.time()
    done = subprocess.run(args, capture_output=True, text=True, env={**os.environ, **(env or {}),
                                                                      "MRS_PROCESS_START": repr(started)})
    if done.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(args)} failed:\n{done.stderr}")
    return time.time() - started, done.stderr


def _probe(stderr: str, name: str) -> float:
    return float(next(line.split()[-1] for line in stderr.splitlines() if line.startswith(f"probe {name}")))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    mrs = [sys.executable, "-m", "app.cli"]
    with tempfile.TemporaryDirectory() as folder:
        problem = Path(folder) / "leg.json"
        _run([*mrs, "example", "synthetic-leg", "-o", str(problem)])
        probe = Path(folder) / "sitecustomize.py"
        probe.write_text(PROBE)
        env = {"PYTHONPATH": folder + os.pathsep + os.environ.get("PYTHONPATH", "")}
        helps, starts, numerics, solves, imports = [], [], [], [], []
        for _ in range(args.repeats):
            helps.append(_run([*mrs, "--help"])[0])
            wall, err = _run([*mrs, "solve", str(problem), "--method", "static"], env)
            starts.append(_probe(err, "solve-start"))
            numerics.append(_probe(err, "numerics-import"))
            solves.append(wall)
            imports.append(_run([sys.executable, "-c", "import solver.api"])[0])
    med = statistics.median
    print(f"mrs --help                                  {med(helps):6.3f} s")
    print(f"mrs solve: process start -> solve entered   {med(starts):6.3f} s")
    print(f"mrs solve: numerical libraries loaded       {med(numerics):6.3f} s (in the solve)")
    print(f"mrs solve: whole command (static, 9 muscles) {med(solves):6.3f} s")
    print(f"python -c 'import solver.api'               {med(imports):6.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
