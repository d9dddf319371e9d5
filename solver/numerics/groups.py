"""Independent groups of a problem, solved apart (one after the other, or at once in forked processes) and merged.

Dofs and muscles form a bipartite graph (a muscle joins the dofs it crosses). When that graph has
several connected components, as with both legs of a gait model, the dynamic NLP is separable:
its cost is a sum over the groups and no constraint couples two of them. Solving the groups apart
gives the same optimum (each group's NLP is exactly its block of the whole one) with sparse
factorizations of half the size.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from ..model.problem import GaitData
from ..model.settings import DynamicSettings
from ..result import COLUMNS, Result, SolveStats, SolveStatus
from .progress import IterationInfo, ProgressCallback, SparseProgress

#: Which outcome of a group decides the merged status: the most severe one.
SEVERITY = (SolveStatus.CONVERGED, SolveStatus.NOT_CONVERGED, SolveStatus.TIME_LIMIT, SolveStatus.INFEASIBLE,
            SolveStatus.STOPPED, SolveStatus.ERROR)



@dataclasses.dataclass(frozen=True)
class Group:
    """Indices of one group's dofs and muscles in the whole problem."""

    dofs: np.ndarray
    muscles: np.ndarray


def independent_groups(data: GaitData) -> list[Group]:
    """The connected components of the dof-muscle crossing graph, in order of their first dof.

    A problem with a muscle that crosses no dof, or a dof no muscle crosses, stays whole.
    """
    pattern = data.crossing_pattern()
    n_dofs = data.n_dofs
    graph = sparse.bmat([[None, sparse.csr_matrix(pattern)], [sparse.csr_matrix(pattern.T), None]])
    _, labels = connected_components(graph, directed=False)
    whole = [Group(np.arange(n_dofs), np.arange(data.n_muscles))]
    groups = [Group(np.flatnonzero(labels[:n_dofs] == c), np.flatnonzero(labels[n_dofs:] == c))
              for c in dict.fromkeys(labels[:n_dofs])]
    if (len(groups) < 2 or sum(len(g.muscles) for g in groups) != data.n_muscles
            or any(len(g.muscles) == 0 for g in groups)):
        return whole
    return groups


def restrict(data: GaitData, group: Group) -> GaitData:
    """The problem made of one group's dofs and muscles (descriptive extras dropped)."""
    return dataclasses.replace(
        data, dofs=tuple(data.dofs[i] for i in group.dofs), joint_torques=data.joint_torques[:, group.dofs],
        muscles=tuple(data.muscles[i] for i in group.muscles),
        muscle_tendon_lengths=data.muscle_tendon_lengths[:, group.muscles],
        moment_arms=data.moment_arms[:, group.dofs][:, :, group.muscles], extra={})


def _scatter(parts: list[np.ndarray | None], indices: list[np.ndarray], width: int) -> np.ndarray | None:
    """Columns of each part placed at its indices in a [K, width] array (None if any part lacks them)."""
    if any(p is None for p in parts):
        return None
    out = np.full((np.asarray(parts[0]).shape[0], width), np.nan)
    for part, where in zip(parts, indices):
        out[:, where] = np.asarray(part)
    return out


def merge(data: GaitData, groups: list[Group], results: list[Result], started: float) -> Result:
    """One result for the whole problem, in its dof and muscle order, from the groups' results."""
    muscle_index = [g.muscles for g in groups]
    index = {"muscles": (muscle_index, data.n_muscles), "dofs": ([g.dofs for g in groups], data.n_dofs)}
    columns = {c.key: _scatter([r.column(c.key) for r in results], *index[c.over]) for c in COLUMNS}
    worst = max(results, key=lambda r: SEVERITY.index(r.status))
    iterations = [r.stats.iterations for r in results]
    if worst.status is SolveStatus.CONVERGED:
        message = (f"converged in {sum(iterations)} iterations ({len(groups)} independent groups of dofs and "
                   f"muscles, solved apart: {' + '.join(map(str, iterations))})")
    else:
        message = f"the group of {', '.join(worst.dofs)}: {worst.message}"
    stats = [r.stats for r in results]
    share = _scatter([np.array([r.stats.extra.get("passive_share", [np.nan] * len(r.muscles))]) for r in results],
                     muscle_index, data.n_muscles)
    merged_stats = SolveStats(
        iterations=sum(iterations), solve_seconds=sum(s.solve_seconds for s in stats),
        total_seconds=time.perf_counter() - started, n_variables=sum(s.n_variables for s in stats),
        n_constraints=sum(s.n_constraints for s in stats),
        max_torque_error=max(s.max_torque_error or 0.0 for s in stats),
        build_seconds=sum(s.build_seconds or 0.0 for s in stats),
        extra={**stats[0].extra,
               "static_guess_iterations": sum(s.extra.get("static_guess_iterations", 0) for s in stats),
               "passive_share": share[0].tolist(), "independent_groups": [list(r.dofs) for r in results],
               "group_iterations": iterations})
    references = [r.static_reference for r in results]
    reference = merge(data, groups, references, started) if all(r is not None for r in references) else None
    return dataclasses.replace(
        results[0], status=worst.status, solver_status=worst.solver_status, message=message,
        objective=float(sum(r.objective for r in results)), dofs=list(data.dofs), muscles=list(data.muscle_names),
        stats=merged_stats, warnings=tuple(dict.fromkeys(w for r in results for w in r.warnings)),
        static_reference=reference, **columns)


def _offset_progress(on_iteration: ProgressCallback | None, iterations: int, objective: float
                     ) -> ProgressCallback | None:
    """A callback numbering iterations after the groups already solved and adding their objective (sparse when
    ``on_iteration`` is)."""
    if on_iteration is None:
        return None
    def offset(info: IterationInfo) -> bool | None:
        return on_iteration(IterationInfo(iteration=info.iteration + iterations, objective=info.objective + objective,
                                          infeasibility=info.infeasibility))
    return SparseProgress(offset) if isinstance(on_iteration, SparseProgress) else offset


def solve_by_groups(data: GaitData, settings: DynamicSettings,
                    solve: Callable[[GaitData, DynamicSettings, ProgressCallback | None], Result],
                    on_iteration: ProgressCallback | None = None, processes: int = 1) -> Result:
    """``solve`` on each independent group (or on the whole when there is one), merged.

    With ``processes`` > 1 (and cores and a single-threaded process to fork from) up to that many groups are
    solved at once (:mod:`.parallel_groups`), else one after the other; the result is the same. A group that is
    stopped (cancel), reaches the time limit or fails ends the run; the groups not solved stay NaN in the result.
    The wall-time limit covers all groups together.
    """
    groups = independent_groups(data) if settings.split_independent_groups else []
    if len(groups) < 2:
        return solve(data, settings, on_iteration)
    started = time.perf_counter()
    from .parallel_groups import can_fork, solve_parallel, usable_cores

    workers = min(processes, len(groups), usable_cores())
    parallel = workers > 1 and can_fork()
    if parallel:
        parts = [(restrict(data, group), settings) for group in groups]
        solved = solve_parallel(parts, solve, workers, on_iteration)
        results = [r for r in solved if r is not None]
        solved_groups = [g for g, r in zip(groups, solved) if r is not None]
    else:
        results = []
        for group in groups:
            part_settings = settings
            if settings.max_wall_time is not None:
                left = max(0.01, settings.max_wall_time - (time.perf_counter() - started))
                part_settings = dataclasses.replace(settings, max_wall_time=left)
            done_iterations = sum(r.stats.iterations for r in results)
            done_objective = sum(r.objective for r in results)
            results.append(solve(restrict(data, group), part_settings,
                                 _offset_progress(on_iteration, done_iterations, done_objective)))
            if results[-1].status in (SolveStatus.STOPPED, SolveStatus.TIME_LIMIT, SolveStatus.ERROR):
                break
        solved_groups = groups[:len(results)]
    merged = merge(data, solved_groups, results, started)
    message = merged.message
    if len(results) < len(groups):
        message += " (the groups after it were not solved)"
    extra = {**merged.stats.extra, "group_processes": workers if parallel else 1}
    return dataclasses.replace(merged, message=message, settings=settings.to_dict(),
                               stats=dataclasses.replace(merged.stats, extra=extra))
