"""Solver benchmark (a script, not a test): `python tests/bench_solver.py [--quick] [--method M]`.

``--robustness`` instead prints, for the gait2392 files, every method from both initial guesses:
status, iterations, objective, the largest reserve over the peak ID torque of its dof, and the
torque-balance error.

Table 1, datasets as rows (9, 18, 43 and 86 muscles): method, mesh intervals, total (build + solve)
seconds, IPOPT seconds, iterations, seconds per iteration, objective and status, at the defaults
with ``passive_fiber_forces: false`` on the gait2392 files (their generic passive forces need
large reserves otherwise); on the both-legs files the legs are solved apart (``split_independent_groups``)
and the iterations are their sum. Table 2: 50 to 800 intervals at 43 muscles. Then the fitted exponents
of time against muscles and against intervals (log-log least squares). Reads ../shared/data.

``--groups`` instead prints the both-legs rows (gait2392, 86 muscles; gait10dof18musc, 18) with the legs solved one
after the other and at once (``group_processes`` 2, forked processes), the wall time of each, their ratio, and the
largest difference of their activations (0 to the last bit: the same solve).

``--subject`` instead prints the subject-specific rows: on mrs_emgwalk_l (43 muscles, passive forces off)
the generic solve beside EMG tracking (``emg_weight`` 100) and their time ratio; the calibration of the
three ultrasound trials (the issue's request) with its parameters and fits; and the synthetic subject's
two-trial calibration with its recovery errors.

``--static`` instead prints the static method on every file (the MRS walking trial also with EMG tracking): the
median of 7 solves' wall time, the share of it in IPOPT, iterations and objective (at the defaults, passive forces
on).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

# One thread per solve, as in every `mrs` process (app.cli.THREAD_ENV): before numpy loads.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import numpy as np  # noqa: E402

from solver import api  # noqa: E402

from shared_data import shared_path  # noqa: E402

DATASETS = (("gait10dof18musc_walk_r", {}), ("gait10dof18musc_walk_both", {}),
            ("gait2392_walk_r", {"passive_fiber_forces": False}),
            ("gait2392_walk_both", {"passive_fiber_forces": False}))
HEADER = (f"{'data':26s} {'M':>3s} {'method':22s} {'N':>4s} {'total_s':>8s} {'ipopt_s':>8s} {'iters':>5s} "
          f"{'s/iter':>7s} {'objective':>10s} {'status'}")


def row(name: str, problem: dict, method: str, options: dict) -> api.Result:
    """Solve once and print one line."""
    result = api.solve(problem, method, options)
    s = result.stats
    print(f"{name:26s} {len(problem['muscles']):3d} {method:22s} {result.settings['mesh_intervals']:4d} "
          f"{s.total_seconds:8.3f} {s.solve_seconds:8.3f} {s.iterations:5d} "
          f"{s.solve_seconds / max(s.iterations, 1):7.3f} "
          f"{result.objective:10.6f} {result.status.value}", flush=True)
    return result


def robustness(problems: dict[str, dict], methods: list[str]) -> None:
    """Every method from both guesses on the gait2392 files (passive fiber forces ignored)."""
    print(f"{'data':22s} {'method':22s} {'guess':8s} {'status':13s} {'iters':>5s} {'total_s':>8s} {'objective':>10s} "
          f"{'reserve/peak':>12s} {'torque_err':>10s}")
    for name in ("gait2392_walk_r", "gait2392_walk_both"):
        problem = problems[name]
        peak = np.max(np.abs(problem["joint_torques"]), axis=0)
        for method in methods:
            for guess in (("static", "constant") if method != "static" else ("-",)):
                options = {"passive_fiber_forces": False, **({"initial_guess": guess} if guess != "-" else {})}
                result = api.solve(problem, method, options)
                share = float(np.max(np.max(np.abs(result.reserve_torques), axis=0) / peak))
                print(f"{name:22s} {method:22s} {guess:8s} {result.status.value:13s} {result.stats.iterations:5d} "
                      f"{result.stats.total_seconds:8.2f} {result.objective:10.6f} {share:12.2e} "
                      f"{result.stats.max_torque_error:10.2e}", flush=True)


US_REQUEST = {
    "method": "tendon-force-implicit",
    "estimate": {"optimal_fiber_length": {"muscles": ["med_gas_l", "lat_gas_l"], "bounds": [0.7, 1.5]},
                 "tendon_slack_length": {"muscles": ["med_gas_l", "lat_gas_l"], "bounds": [0.7, 1.5]},
                 "tendon_stiffness": {"muscles": ["med_gas_l", "lat_gas_l", "soleus_l"], "bounds": [0.2, 1.2]}},
    "couple": {"optimal_fiber_length": [["med_gas_l", "lat_gas_l"]],
               "tendon_stiffness": [["med_gas_l", "lat_gas_l", "soleus_l"]]},
    "track": {"ultrasound": {"weight": 1.0}, "emg": {"weight": 0.1}}, "options": {}}


def _mean_r(result: api.Result) -> float:
    return float(np.mean([fit["r"] for fit in result.extra["emg_fit"].values()]))


def _calibration_rows(name: str, request: dict) -> api.Calibration:
    """Calibrate once; print the time, iterations, parameters and each trial's fits."""
    calibration = api.calibrate(request)
    s = calibration.stats
    print(f"{name}: {calibration.status.value}, {s['iterations']} iterations, {s['total_seconds']:.1f} s total "
          f"({s['solve_seconds']:.1f} s in IPOPT), {s['n_trials']} trials, {s['n_variables']} variables", flush=True)
    for muscle, values in calibration.parameters().items():
        for parameter, value in values.items():
            print(f"  {muscle:12s} {parameter:22s} scale {value['scale']:.4f}  {value['model_value']:.5g} -> "
                  f"{value['value']:.5g}")
    for trial_name, result in zip(calibration.request.trial_names, calibration.results):
        fits = result.extra.get("ultrasound_fit") or {}
        text = ", ".join(f"{m} {f['rms_mm']:.2f} mm RMS (r {f['r']:.2f})" for m, f in fits.items())
        print(f"  trial {trial_name}: {text}")
    return calibration


STATIC_CASES = (*((name, {}) for name, _ in DATASETS), ("mrs_emgwalk_l", {}), ("mrs_emgwalk_l", {"emg_weight": 100.0}),
                ("mrs_ustrial1_l", {}))


def static_rows(repeats: int = 7) -> None:
    """The static method's median wall time per file, and how much of it IPOPT's solve is (the rest: set-up)."""
    print(f"{'data':26s} {'options':22s} {'M':>3s} {'frames':>6s} {'median_ms':>9s} {'ipopt_ms':>8s} {'iters':>5s} "
          f"{'objective':>22s} status")
    for name, options in STATIC_CASES:
        problem = json.loads(shared_path(name + ".json").read_text())
        api.solve(problem, "static", options)  # first-use costs outside the timings
        walls, results = [], []
        for _ in range(repeats):
            started = time.perf_counter()
            results.append(api.solve(problem, "static", options))
            walls.append(time.perf_counter() - started)
        middle = sorted(range(repeats), key=walls.__getitem__)[repeats // 2]
        result = results[middle]
        print(f"{name:26s} {json.dumps(options):22s} {len(problem['muscles']):3d} {len(problem['time']):6d} "
              f"{1e3 * walls[middle]:9.1f} {1e3 * result.stats.solve_seconds:8.1f} {result.stats.iterations:5d} "
              f"{result.objective!r:>22} {result.status.value}", flush=True)


def subject_rows() -> None:
    """EMG tracking against the generic solve; the ultrasound and synthetic calibrations."""
    from solver.examples import subject

    problem = json.loads(shared_path("mrs_emgwalk_l.json").read_text())
    print("EMG tracking: mrs_emgwalk_l (43 muscles, 14 channels), tendon-force-implicit, passive forces off")
    print(HEADER)
    generic = row("mrs_emgwalk_l generic", problem, "tendon-force-implicit", {"passive_fiber_forces": False})
    tracked = row("mrs_emgwalk_l emg_weight 100", problem, "tendon-force-implicit",
                  {"passive_fiber_forces": False, "emg_weight": 100.0})
    print(f"EMG tracking / generic: {tracked.stats.total_seconds / generic.stats.total_seconds:.2f}x time, "
          f"{tracked.stats.iterations / max(generic.stats.iterations, 1):.2f}x iterations; mean r "
          f"{_mean_r(generic):.3f} -> {_mean_r(tracked):.3f}", flush=True)
    trials = [json.loads(shared_path(f"mrs_ustrial{i}_l.json").read_text()) for i in (1, 2, 4)]
    _calibration_rows("Ultrasound calibration, mrs_ustrial1/2/4_l (43 muscles, 5 dofs)",
                      {**US_REQUEST, "trials": trials})
    synthetic = _calibration_rows("Synthetic subject, 2 trials of 101 frames", subject.make_request())
    for parameter, by_muscle in synthetic.scales.items():
        errors = ", ".join(f"{m} {100 * (s / subject.TRUE_SCALES[m][parameter] - 1):+.3f}%"
                           for m, s in by_muscle.items())
        print(f"  recovery {parameter}: {errors}")


def exponent(sizes: list[float], seconds: list[float]) -> float:
    """The slope of log(seconds) against log(size)."""
    return float(np.polyfit(np.log(sizes), np.log(seconds), 1)[0])


def group_rows(problems: dict, method: str, base: dict) -> None:
    """Both legs with their groups solved one after the other and at once (wall time, as a user waits)."""
    print(f"Both legs, {method}, {base['transcription']}, 200 intervals: groups one after the other vs at once")
    for name, options in DATASETS:
        if not name.endswith("_both"):
            continue
        walls, results = [], []
        for processes in (1, 2):
            started = time.perf_counter()
            results.append(api.solve(problems[name], method, {**base, **options}, group_processes=processes))
            walls.append(time.perf_counter() - started)
        sequential, parallel = results
        diff = float(np.nanmax(np.abs(sequential.activations - parallel.activations)))
        print(f"{name:26s} {len(problems[name]['muscles']):3d} muscles: one after the other {walls[0]:6.2f} s, "
              f"at once {walls[1]:6.2f} s ({parallel.stats.extra['group_processes']} processes), "
              f"x{walls[0] / walls[1]:.2f}; iterations {sequential.stats.iterations} / {parallel.stats.iterations}, "
              f"objective difference {abs(sequential.objective - parallel.objective):.1e}, "
              f"largest activation difference {diff:.1e}", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="table 2 only at 50, 100 and 200 intervals")
    parser.add_argument("--method", default="tendon-force-implicit")
    parser.add_argument("--transcription", default="radau")
    parser.add_argument("--robustness", action="store_true", help="every method from both guesses on gait2392")
    parser.add_argument("--subject", action="store_true", help="EMG tracking and calibration rows (MRS subjects)")
    parser.add_argument("--groups", action="store_true", help="both legs one after the other and at once")
    parser.add_argument("--static", action="store_true", help="the static method's wall time on every file")
    args = parser.parse_args()
    if not shared_path(DATASETS[0][0] + ".json").exists():
        print(f"skipped: {shared_path(DATASETS[0][0] + '.json')} not found", file=sys.stderr)
        return 0
    problems = {name: json.loads(shared_path(name + ".json").read_text()) for name, _ in DATASETS}
    api.solve(problems[DATASETS[0][0]], "static")  # load IPOPT once, outside the timings
    if args.robustness:
        robustness(problems, ["static", *api.DYNAMIC_FORMULATIONS])
        return 0
    if args.subject:
        subject_rows()
        return 0
    if args.static:
        static_rows()
        return 0
    if args.groups:
        group_rows(problems, args.method, {"transcription": args.transcription})
        return 0
    base = {"transcription": args.transcription}
    print(f"Table 1: datasets, {args.method}, {args.transcription}, 200 intervals, default tolerance")
    print(HEADER)
    muscles, seconds = [], []
    for name, options in DATASETS:
        result = row(name, problems[name], args.method, {**base, **options})
        muscles.append(len(problems[name]["muscles"]))
        seconds.append(result.stats.total_seconds)
    print(f"Table 2: gait2392_walk_r (43 muscles), {args.method}, intervals")
    print(HEADER)
    intervals = (50, 100, 200) if args.quick else (50, 100, 200, 400, 800)
    interval_seconds = []
    for n in intervals:
        result = row("gait2392_walk_r", problems["gait2392_walk_r"], args.method,
                     {**base, **DATASETS[2][1], "mesh_intervals": n})
        interval_seconds.append(result.stats.total_seconds)
    print(f"exponent of total time vs muscles (9, 18, 43, 86): {exponent(muscles, seconds):.2f}")
    print(f"exponent of total time vs intervals ({intervals[0]}-{intervals[-1]}, 43 muscles): "
          f"{exponent(list(intervals), interval_seconds):.2f}")
    return 0


if __name__ == "__main__":
    started = time.perf_counter()
    code = main()
    print(f"benchmark wall time {time.perf_counter() - started:.1f} s")
    raise SystemExit(code)
