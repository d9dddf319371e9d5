"""Independent groups (both legs) solved apart give the whole problem's optimum, merged in its order."""

from __future__ import annotations

import os

import numpy as np
import pytest

from solver import api
from solver.examples.two_dof import make_problem
from solver.model.problem import GaitData
from solver.numerics.groups import independent_groups
from solver.numerics.parallel_groups import can_fork, usable_cores

from harness import wait_for

OPTIONS = {"mesh_intervals": 30, "tolerance": 1e-8}


def two_legs(n_frames: int = 41) -> dict:
    """Two synthetic legs (different activation patterns) in one problem, the left one's names suffixed,
    with the left leg's muscles listed first so that the merge has to restore an interleaved order."""
    right, left = make_problem(n_frames=n_frames, seed=0), make_problem(n_frames=n_frames, seed=1)
    problem = dict(right)
    problem["dofs"] = [f"{d}_r" for d in right["dofs"]] + [f"{d}_l" for d in left["dofs"]]
    muscles_l = [{**m, "name": m["name"] + "_l"} for m in left["muscles"]]
    problem["muscles"] = muscles_l + right["muscles"]
    problem["joint_torques"] = np.hstack([right["joint_torques"], left["joint_torques"]]).tolist()
    problem["muscle_tendon_lengths"] = np.hstack([left["muscle_tendon_lengths"],
                                                  right["muscle_tendon_lengths"]]).tolist()
    arms_r, arms_l = np.array(right["moment_arms"]), np.array(left["moment_arms"])
    n, d, m = arms_r.shape
    arms = np.zeros((n, 2 * d, 2 * m))
    arms[:, :d, m:] = arms_r
    arms[:, d:, :m] = arms_l
    problem["moment_arms"] = arms.tolist()
    for key in ("joint_angles", "joint_velocities", "joint_accelerations"):
        problem.pop(key, None)
    return problem


@pytest.fixture(scope="module")
def problem() -> dict:
    return two_legs()


@pytest.fixture(scope="module")
def split(problem) -> api.Result:
    return api.solve(problem, "tendon-force-implicit", OPTIONS)


@pytest.fixture(scope="module")
def whole(problem) -> api.Result:
    return api.solve(problem, "tendon-force-implicit", {**OPTIONS, "split_independent_groups": False})


def test_the_legs_are_found_as_two_groups_and_a_single_leg_stays_whole(problem):
    groups = independent_groups(GaitData.from_dict(problem))
    assert [list(g.dofs) for g in groups] == [[0, 1], [2, 3]]
    assert [list(g.muscles) for g in groups] == [list(range(6, 12)), list(range(6))]
    assert len(independent_groups(GaitData.from_dict(make_problem()))) == 1


def test_a_muscle_crossing_no_dof_keeps_the_problem_whole(problem):
    arms = np.array(problem["moment_arms"])
    arms[:, :, 0] = 0.0
    assert len(independent_groups(GaitData.from_dict({**problem, "moment_arms": arms.tolist()}))) == 1


def test_a_dof_no_muscle_crosses_keeps_the_problem_whole(problem):
    arms = np.array(problem["moment_arms"])
    arms = np.concatenate([arms, np.zeros_like(arms[:, :1, :])], axis=1)  # a dof left to its reserve
    torques = np.hstack([np.array(problem["joint_torques"]), np.zeros((arms.shape[0], 1))])
    extended = {**problem, "dofs": [*problem["dofs"], "lumbar_extension"], "moment_arms": arms.tolist(),
                "joint_torques": torques.tolist()}
    data = GaitData.from_dict(extended)
    assert data.crossing_pattern().any(axis=0).all()  # every muscle still crosses a dof
    assert len(independent_groups(data)) == 1


def test_groups_solved_apart_reach_the_whole_problems_optimum(split, whole):
    assert split.converged and whole.converged
    assert split.stats.extra["group_iterations"] and len(split.stats.extra["group_iterations"]) == 2
    assert "group_iterations" not in whole.stats.extra
    assert split.objective == pytest.approx(whole.objective, rel=1e-6)
    assert split.muscles == whole.muscles and split.dofs == whole.dofs
    for name in ("activations", "excitations", "tendon_forces", "fiber_lengths", "reserve_torques"):
        a, b = np.asarray(getattr(split, name)), np.asarray(getattr(whole, name))
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, atol=2e-4 * max(1.0, np.max(np.abs(b))), err_msg=name)


def test_merged_result_holds_the_torque_balance_of_the_whole_problem(split, problem):
    # against the input's own moment arms at the result's points: the merge put every column in place
    arms = np.array(problem["moment_arms"])
    times = np.array(problem["time"])
    arms_at = np.stack([np.stack([np.interp(split.time, times, arms[:, d, m]) for m in range(arms.shape[2])], axis=1)
                        for d in range(arms.shape[1])], axis=1)
    torque = np.einsum("kdm,km->kd", arms_at, np.asarray(split.tendon_forces)) + np.asarray(split.reserve_torques)
    np.testing.assert_allclose(torque, np.asarray(split.muscle_torques) + np.asarray(split.reserve_torques),
                               atol=5e-2 * np.max(np.abs(torque)))
    assert split.stats.max_torque_error < 1e-6
    share = split.stats.extra["passive_share"]
    assert len(share) == len(split.muscles) and all(0.0 <= s <= 1.0 for s in share)
    reference = split.static_reference
    assert reference.muscles == split.muscles and reference.tendon_forces.shape == (len(split.time), len(split.muscles))


def test_progress_runs_on_across_the_groups_and_a_stop_in_the_first_ends_the_run(problem):
    seen = []
    result = api.solve(problem, "tendon-force-implicit", OPTIONS, on_iteration=lambda info: seen.append(info))
    numbers = [i.iteration for i in seen]
    assert numbers == sorted(numbers) and numbers[-1] >= result.stats.iterations - 1
    stopped = api.solve(problem, "tendon-force-implicit", OPTIONS, on_iteration=lambda info: info.iteration >= 3)
    assert stopped.status.value == "stopped"
    assert "not solved" in stopped.message
    second = [stopped.muscles.index(m) for m in stopped.muscles if m.endswith("_l")]
    assert np.all(np.isnan(np.asarray(stopped.activations)[:, second]))


needs_two_cores = pytest.mark.skipif(usable_cores() < 2 or not can_fork(),
                                     reason="solving groups at once needs two cores and a fork")


def _single_threaded() -> None:
    """Fail with the culprits when an earlier test left a thread running (this process could not fork)."""
    import threading

    assert can_fork(), f"threads left running by earlier tests: {[t.name for t in threading.enumerate()]}"


@needs_two_cores
def test_groups_solved_at_once_give_exactly_the_sequential_result(problem, split):
    _single_threaded()
    parallel = api.solve(problem, "tendon-force-implicit", OPTIONS, group_processes=2)
    assert parallel.stats.extra["group_processes"] == 2 and split.stats.extra["group_processes"] == 1
    assert parallel.status is split.status and parallel.stats.iterations == split.stats.iterations
    assert parallel.objective == pytest.approx(split.objective, rel=1e-9, abs=1e-12)
    for column in api.RESULT_COLUMNS:
        a, b = parallel.column(column.key), split.column(column.key)
        assert (a is None) == (b is None), column.key
        if a is not None:
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, err_msg=column.key)
    np.testing.assert_allclose(parallel.static_reference.activations, split.static_reference.activations,
                               rtol=1e-9, atol=1e-12)


@needs_two_cores
def test_groups_at_once_report_progress_as_one_run_and_stop_together(problem):
    _single_threaded()
    seen = []
    result = api.solve(problem, "tendon-force-implicit", OPTIONS, on_iteration=seen.append, group_processes=2)
    assert seen and max(i.iteration for i in seen) == result.stats.iterations
    stopped = api.solve(problem, "tendon-force-implicit", OPTIONS, on_iteration=lambda info: info.iteration >= 3,
                        group_processes=2)
    assert stopped.status.value == "stopped"
    assert stopped.stats.iterations < result.stats.iterations


@needs_two_cores
def test_a_failing_group_solve_raises_in_the_parent():
    from solver.numerics.parallel_groups import solve_parallel

    def solve(part, settings, on_iteration):  # noqa: ANN001, ANN202
        if part == "bad":
            raise ValueError("bad group")
        if part == "dies":
            os._exit(3)
        return part

    with pytest.raises(ValueError, match="bad group"):
        solve_parallel([("bad", None)], solve, 2)
    with pytest.raises(RuntimeError, match="exit code 3"):
        solve_parallel([("dies", None)], solve, 2)


@needs_two_cores
def test_a_workers_solve_process_solves_the_groups_at_once(problem):
    from app.worker.child import SolveProcesses

    solves = SolveProcesses(group_processes=2)
    try:
        result = solves.solve(problem, "tendon-force-implicit", OPTIONS, on_iteration=lambda info: None,
                              check=lambda: False)
    finally:
        solves.stop()
    assert result.converged and result.stats.extra["group_processes"] == 2


def test_one_worker_solves_groups_on_every_core_and_a_pool_of_several_one_at_a_time(monkeypatch):
    from app.config import Settings
    from app.worker.loop import group_processes
    from app.worker.processes import WorkerPool

    monkeypatch.delenv("MRS_GROUP_PROCESSES", raising=False)
    assert "MRS_GROUP_PROCESSES" not in WorkerPool(1, "sqlite://").env
    assert WorkerPool(2, "sqlite://").env["MRS_GROUP_PROCESSES"] == "1"
    assert group_processes(Settings()) == usable_cores()
    assert group_processes(Settings(group_processes=1)) == 1


@needs_two_cores
def test_the_group_processes_die_with_a_killed_solve_process():
    import signal
    import threading
    from pathlib import Path

    from app.worker.child import Crashed, SolveProcesses

    big = two_legs(n_frames=201)
    options = {"mesh_intervals": 1500, "transcription": "trapezoidal", "initial_guess": "constant"}
    solves = SolveProcesses(group_processes=2)
    solves.start()
    solver_pid = solves._spare.proc.pid

    def children(pid: int) -> list[int]:
        path = Path(f"/proc/{pid}/task/{pid}/children")
        return [int(p) for p in path.read_text().split()] if path.exists() else []

    outcome: list[BaseException] = []

    def run() -> None:
        try:
            solves.solve(big, "tendon-force-implicit", options, on_iteration=lambda info: None, check=lambda: False)
        except BaseException as exc:  # noqa: BLE001 - the test looks at it
            outcome.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    try:
        groups = wait_for(lambda: len(children(solver_pid)) == 2 and children(solver_pid), 60, 0.05, "two groups")
        os.kill(solver_pid, signal.SIGKILL)
        thread.join(timeout=30)
        assert outcome and isinstance(outcome[0], Crashed)
        wait_for(lambda: not any(Path(f"/proc/{pid}").exists() and "Z" not in _state(pid) for pid in groups),
                 10, 0.05, "the group processes to die")
    finally:
        solves.stop()


def _state(pid: int) -> str:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"


@needs_two_cores
def test_a_stop_asked_of_a_workers_solve_process_stops_every_group(problem):
    from app.worker.child import SolveProcesses

    seen = []
    solves = SolveProcesses(group_processes=2)
    try:
        result = solves.solve(problem, "tendon-force-implicit", {**OPTIONS, "initial_guess": "constant"},
                              on_iteration=seen.append, check=lambda: len(seen) >= 2)
    finally:
        solves.stop()
    assert result.status.value == "stopped" and result.stats.extra["group_processes"] == 2
    assert np.isfinite(np.asarray(result.activations)).all()  # both groups kept their last iterate


def test_mrs_solve_solves_the_groups_at_once_by_default_and_refuses_zero_processes(problem, tmp_path):
    import json
    import subprocess
    import sys

    (tmp_path / "legs.json").write_text(json.dumps(problem))
    base = [sys.executable, "-m", "app.cli", "solve", "legs.json", "--method", "tendon-force-implicit",
            "--mesh-intervals", "30"]
    done = subprocess.run([*base, "-o", "r.json"], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    expected = 2 if usable_cores() >= 2 else 1
    assert json.loads((tmp_path / "r.json").read_text())["stats"]["group_processes"] == expected
    refused = subprocess.run([*base, "--group-processes", "0"], cwd=tmp_path, capture_output=True, text=True)
    assert refused.returncode == 2 and refused.stderr.strip() == "error: --group-processes 0: must be at least 1"
