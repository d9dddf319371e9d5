"""SX functions compiled to C give the interpreter's values, are cached on disk, and fall back when they cannot be."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from solver import methods
from solver.examples.two_dof import make_problem
from solver.methods import dynamic
from solver.numerics import compiled_functions as cf
from solver.numerics import derivatives

needs_compiler = pytest.mark.skipif(cf.compiler() is None, reason="no C compiler (cc or $CC)")


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    """Each test its own empty cache, compiling on."""
    monkeypatch.setenv(cf.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.delenv(cf.SWITCH_ENV, raising=False)


def _function() -> ca.Function:
    """A small function with the operations the point functions use (exp, log, sqrt, powers, fmax, if_else)."""
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    y = ca.vertcat(ca.exp(x[0] * p[0]) + ca.log(1 + x[1] ** 2), ca.sqrt(x[2] ** 2 + p[1]) * ca.tanh(x[0]),
                   ca.fmax(x[1], 0.1) / (1 + x[2] ** 3), ca.if_else(x[0] > 0.2, ca.sin(x[1]), ca.cos(x[2])))
    return ca.Function("small_point", [x, p], [y, ca.jacobian(y, x)])


def _values(function: ca.Function, *args) -> list[np.ndarray]:
    out = function(*args)
    return [np.asarray(ca.densify(v)) for v in (out if isinstance(out, (list, tuple)) else [out])]


@needs_compiler
def test_compiled_values_equal_the_interpreter():
    function = _function()
    (fast,) = cf.compiled([function])
    assert fast.is_a("External")
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, p = rng.uniform(-1, 1, 3), rng.uniform(0.1, 2, 2)
        for ours, theirs in zip(_values(fast, x, p), _values(function, x, p)):
            np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-300)


@needs_compiler
def test_second_call_loads_the_cached_library_without_compiling():
    function = _function()
    before = cf.CompileCounts(**vars(cf.counts))
    cf.compiled([function])
    assert cf.counts.compiled == before.compiled + 1
    (library,) = list(cf.cache_dir().glob("*.so"))
    stamp = library.stat().st_mtime_ns
    (again,) = cf.compiled([_function()])
    assert again.is_a("External")
    assert cf.counts.compiled == before.compiled + 1 and cf.counts.loaded == before.loaded + 1
    assert library.stat().st_mtime_ns == stamp
    assert not [p for p in cf.cache_dir().iterdir() if p not in (library, library.with_suffix(".lock"))]


@needs_compiler
def test_a_compile_is_announced_to_a_listener_and_a_cached_load_is_not():
    """What a job's progress and `mrs solve` show while a new model compiles (seconds before IPOPT's first
    iteration); no listener, no cost."""
    from solver.numerics import phases

    heard: list[str] = []
    cf.compiled([_function()])  # nobody listens: nothing to hear, nothing fails
    assert heard == []
    with phases.listening(heard.append):
        cf.compiled([_function()])  # cached now
        assert heard == []
        x = ca.SX.sym("x")
        cf.compiled([ca.Function("other_point", [x], [ca.exp(x) ** 2]), ca.Function("third_point", [x], [x ** 3])])
    assert heard == ["compiling 2 point function(s) of this model to C: its first solve only, later ones load them "
                     "from the cache"]
    phases.announce("heard by nobody")  # outside the block
    assert len(heard) == 1


@needs_compiler
def test_a_corrupt_library_is_compiled_again():
    function = _function()
    cf.compiled([function])
    (library,) = list(cf.cache_dir().glob("*.so"))
    library.write_bytes(b"not a library")
    (fast,) = cf.compiled([function])
    assert fast.is_a("External")


def test_no_compiler_falls_back_to_the_function(monkeypatch):
    monkeypatch.setattr(cf.shutil, "which", lambda name: None)
    function = _function()
    assert cf.compiler() is None and not cf.enabled()
    assert cf.compiled([function]) == [function]
    assert not cf.cache_dir().exists()


def test_a_failing_compiler_falls_back_to_the_function(monkeypatch, tmp_path):
    broken = tmp_path / "broken-cc"
    broken.write_text("#!/bin/sh\nexit 1\n")
    broken.chmod(0o755)
    monkeypatch.setenv("CC", str(broken))
    function = _function()
    assert cf.compiled([function]) == [function]
    assert [p.suffix for p in cf.cache_dir().iterdir()] == [".lock"]  # neither a library nor a temporary file


def test_switched_off_by_the_environment(monkeypatch):
    monkeypatch.setenv(cf.SWITCH_ENV, "0")
    function = _function()
    assert not cf.enabled()
    assert cf.compiled([function]) == [function]
    assert not cf.cache_dir().exists()


def _derivative_values(compile_work: float, monkeypatch, tracking: bool, **options) -> tuple[list[np.ndarray], int]:
    """The NLP's gradient, Jacobian and Hessian at a fixed point, and how many point functions were compiled."""
    monkeypatch.setattr(derivatives, "COMPILE_WORK", compile_work)
    raw = make_problem(n_frames=21, duration=0.4, muscles=4)
    if tracking:
        names = [m["name"] for m in raw["muscles"]]
        raw = {**raw, "emg": {"time": raw["time"], "channels": ["A"], "values": [[0.3 + 0.1 * np.sin(5 * t)]
                                                                                  for t in raw["time"]],
                              "muscles": {"A": names[:2]}}}
    data, settings = methods.validate(raw, "tendon-force-implicit",
                                      {"mesh_intervals": 6, **({"emg_weight": 2.0} if tracking else {}), **options})
    before = cf.counts.compiled + cf.counts.loaded
    problem = dynamic.build_problem(data, settings)
    assert problem.tracking.n_scales == (2 if tracking else 0)  # one scale factor per muscle
    d = problem.derivatives
    used = cf.counts.compiled + cf.counts.loaded - before
    rng = np.random.default_rng(5)
    x, lam_g = rng.uniform(0.1, 0.6, d.jac_g.size1_in(0)), rng.standard_normal(d.hess_lag.size1_in(3))
    values = ca.Function("fg", [problem.x], [problem.objective, problem.constraints])  # what IPOPT's nlp_f, nlp_g are
    return [*_values(values, x), *_values(d.grad_f, x, []), *_values(d.jac_g, x, []),
            *_values(d.hess_lag, x, [], 0.7, lam_g)], used


@needs_compiler
@pytest.mark.parametrize("tracking", [False, True])
def test_compiled_nlp_derivatives_equal_the_interpreted_ones(monkeypatch, tracking):
    """The NLP's objective and constraints and their derivatives; also with EMG scale factors (globals: the point
    functions' third input and summed outputs)."""
    theirs, none = _derivative_values(float("inf"), monkeypatch, tracking)
    ours, used = _derivative_values(0.0, monkeypatch, tracking)
    assert none == 0 and used == 5  # the values, the integrand, the cost, first and second order
    for a, b in zip(ours, theirs):
        assert a.shape == b.shape and np.max(np.abs(b)) > 0
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))


@needs_compiler
def test_a_cached_segment_is_loaded_without_building_its_derivatives(monkeypatch):
    """The second build of the same problem finds the five libraries by the point function alone (no SX derivatives
    built, nothing compiled) and gives the same values."""
    first, used = _derivative_values(0.0, monkeypatch, False)
    assert used == 5
    compiled_before = cf.counts.compiled

    def never(*args, **kwargs):
        raise AssertionError("the derivative functions were built again")

    monkeypatch.setattr(derivatives, "_maybe_compiled", never)
    again, used = _derivative_values(0.0, monkeypatch, False)
    assert used == 5 and cf.counts.compiled == compiled_before
    for a, b in zip(again, first):
        np.testing.assert_array_equal(a, b)


def test_small_segments_stay_interpreted(monkeypatch):
    """The default threshold: the small example is far below it, so nothing is generated or compiled."""
    _, used = _derivative_values(derivatives.COMPILE_WORK, monkeypatch, False)
    assert used == 0 and not cf.cache_dir().exists()


@needs_compiler
def test_two_processes_compiling_the_same_function_at_once_share_one_library():
    """Each compiles into its own temporary file and renames it into place: one library, no leftovers."""
    import subprocess
    import sys
    from pathlib import Path

    script = ("import sys; sys.path.insert(0, sys.argv[1]); import test_compiled_functions as t; "
              "from solver.numerics import compiled_functions as cf; "
              "(f,) = cf.compiled([t._function()]); print(f.is_a('External'), cf.counts.compiled)")
    here = str(Path(__file__).parent)
    runs = [subprocess.Popen([sys.executable, "-c", script, here], stdout=subprocess.PIPE, text=True)
            for _ in range(2)]
    outputs = [run.communicate(timeout=120)[0].split() for run in runs]
    assert all(out[0] == "True" for out in outputs)
    assert sorted(p.suffix for p in cf.cache_dir().iterdir()) == [".lock", ".so"]
    assert sorted(int(out[1]) for out in outputs) == [0, 1]  # one compiled it, the other waited and loaded it


@needs_compiler
def test_a_solve_with_a_short_time_limit_compiles_nothing_new_but_uses_what_is_cached(monkeypatch):
    """A cold compile comes before IPOPT's clock starts: under COLD_COMPILE_MIN_WALL_TIME the job's limit stays its
    own (interpreted, as before compiling existed), and libraries compiled by an earlier solve are still used."""
    short = 0.5 * derivatives.COLD_COMPILE_MIN_WALL_TIME
    interpreted, used = _derivative_values(0.0, monkeypatch, False, max_wall_time=short)
    assert used == 0 and not list(cf.cache_dir().glob("*.so"))  # nothing compiled, nothing loaded
    compiled, used = _derivative_values(0.0, monkeypatch, False, max_wall_time=derivatives.COLD_COMPILE_MIN_WALL_TIME)
    assert used == 5
    again, used = _derivative_values(0.0, monkeypatch, False, max_wall_time=short)
    assert used == 5  # loaded from the cache
    for a, b, c in zip(interpreted, compiled, again):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))
        np.testing.assert_array_equal(b, c)
