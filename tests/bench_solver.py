"""Solver benchmark (a script, not a test): `python tests/bench_solver.py [--quick]`.

Prints, for fiber-length-implicit and tendon-force-implicit, total (build + solve) and IPOPT seconds
and iterations at 50..800 mesh intervals on the right-leg walking file and at 200 on both legs,
plus the objective's distance from the tight-tolerance optimum. Reads ../shared/data.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from solver import api

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
FORMULATIONS = ("fiber-length-implicit", "tendon-force-implicit")


def run(problem: dict, formulation: str, options: dict, repeats: int) -> api.Result:
    """Best of ``repeats`` runs (by total seconds)."""
    best = None
    for _ in range(repeats):
        result = api.solve(problem, formulation, options)
        if best is None or result.stats.total_seconds < best.stats.total_seconds:
            best = result
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="only 50-200 intervals, one repeat")
    parser.add_argument("--transcription", default="hermite-simpson")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    right = DATA / "gait10dof18musc_walk_r.json"
    both = DATA / "gait10dof18musc_walk_both.json"
    if not right.exists():
        print(f"skipped: {right} not found", file=sys.stderr)
        return 0
    problems = {"walk_r": json.loads(right.read_text()), "walk_both": json.loads(both.read_text())}
    api.solve(problems["walk_r"], "static")  # load IPOPT once, outside the timings
    repeats = 1 if args.quick else args.repeats
    intervals = (50, 100, 200) if args.quick else (50, 100, 200, 400, 800)
    cases = [("walk_r", n) for n in intervals] + [("walk_both", 200)]
    print(f"transcription {args.transcription}, best of {repeats}; objective gap = objective / tight optimum - 1")
    print(f"{'data':10s} {'formulation':22s} {'N':>4s} {'total_s':>8s} {'ipopt_s':>8s} {'iters':>5s} "
          f"{'objective':>10s} {'gap':>9s} {'status'}")
    for name, n in cases:
        for formulation in FORMULATIONS:
            options = {"mesh_intervals": n, "transcription": args.transcription}
            result = run(problems[name], formulation, options, repeats)
            tight = api.solve(problems[name], formulation, {**options, "tolerance": 1e-10})
            gap = result.objective / tight.objective - 1
            s = result.stats
            print(f"{name:10s} {formulation:22s} {n:4d} {s.total_seconds:8.3f} {s.solve_seconds:8.3f} "
                  f"{s.iterations:5d} {result.objective:10.6f} {gap:9.1e} {result.solver_status}",
                  flush=True)
    return 0


if __name__ == "__main__":
    started = time.perf_counter()
    code = main()
    print(f"benchmark wall time {time.perf_counter() - started:.1f} s")
    raise SystemExit(code)
