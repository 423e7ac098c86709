"""Drawing initial conditions and solving them, with rejection and redraw (protocol §2).

Reproducibility: trajectory ``i`` of a set draws its initial conditions from its own random
stream ``default_rng([seed, split_id, i])``, redrawing from the same stream after each
rejection. Trajectory ``i`` therefore depends only on ``(seed, split, i)``: a set grows by
solving only the new indices, and the result is bit-identical whatever the number of
worker processes.
"""

from __future__ import annotations

import json
import os
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from src.control.lqr import LQR
from src.data.dataset import DatasetSpec
from src.data.solver import SolverSettings, TrajectorySolver, make_solver
from src.data.trajectory import BVPFailure, Trajectory
from src.lifetime import watch_parent
from src.problems import problem_identity
from src.problems.base import OptimalControlProblem
from src.runtime import limited_threads, reuse_freed_memory


def split_id(split: str) -> int:
    """A stable integer for a split name (``train``, ``test``, ...), unlike ``hash``."""
    return zlib.crc32(split.encode())


def trajectory_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """The random stream of trajectory ``index`` of ``split`` under ``seed``."""
    return np.random.default_rng([int(seed), split_id(split), int(index)])


@dataclass
class SolvedTrajectory:
    """A solved trajectory with its index, initial condition and rejection count."""

    index: int
    x0: np.ndarray
    trajectory: Trajectory
    rejected: int
    seconds: float
    failures: list[str]


class TooManyRejections(RuntimeError):
    """Every redraw of an initial condition failed."""


_SOLVERS: dict[tuple[str, SolverSettings], TrajectorySolver] = {}


def _solver(problem: OptimalControlProblem, lqr: LQR, settings: SolverSettings) -> TrajectorySolver:
    """One solver per process and configuration: the direct method's NLP is built once.
    A problem is named by its config, as in the dataset key."""
    key = (json.dumps(problem_identity(problem.config()), sort_keys=True), settings)
    if key not in _SOLVERS:
        _SOLVERS[key] = make_solver(problem, lqr, settings)
    return _SOLVERS[key]


def solve_one(spec: DatasetSpec, lqr: LQR, index: int, max_attempts: int = 20) -> SolvedTrajectory:
    """Draw and solve trajectory ``index`` of ``spec``, redrawing after each failed solve."""
    start = time.perf_counter()
    solver = _solver(spec.problem, lqr, spec.solver)
    rng = trajectory_rng(spec.seed, spec.split, index)
    failures: list[str] = []
    for attempt in range(max_attempts):
        x0 = spec.initial_condition(rng)
        try:
            traj = solver.solve(x0)
        except BVPFailure as exc:
            failures.append(str(exc))
            continue
        return SolvedTrajectory(index, x0, traj, attempt, time.perf_counter() - start, failures)
    raise TooManyRejections(
        f"trajectory {index} of {spec.split!r} (seed {spec.seed}): all {max_attempts} initial "
        f"conditions failed; last: {failures[-1]}"
    )


def _in_worker(solve, *args):
    """``solve(*args)`` in a BVP worker process: its entry point, so it sets the process up
    (:mod:`src.runtime`; one thread, since the parallelism is across trajectories)."""
    os.environ["OMP_NUM_THREADS"] = "1"  # for libraries that start OpenMP later (IPOPT's)
    reuse_freed_memory()
    with limited_threads(1):
        return solve(*args)


def _workers():
    """The BVP workers' pool settings: each worker, as it starts, watches its parent (named
    here: it may be gone by then), so a killed trial's solvers do not solve on."""
    from joblib import parallel_config

    return parallel_config(backend="loky", initializer=watch_parent, initargs=(os.getpid(),))


def solve_many(
    spec: DatasetSpec, lqr: LQR, indices: list[int], n_jobs: int = 1
) -> Iterator[SolvedTrajectory]:
    """Solve trajectories ``indices`` of ``spec``, yielding them as they finish (order not
    guaranteed).

    ``n_jobs > 1`` spreads them over worker processes (joblib/loky); ``-1`` uses every core.
    """
    if n_jobs == 1 or len(indices) <= 1:
        for i in indices:
            yield solve_one(spec, lqr, i)
        return
    from joblib import Parallel, delayed

    with _workers():
        parallel = Parallel(n_jobs=n_jobs, return_as="generator_unordered")
        yield from parallel(delayed(_in_worker)(solve_one, spec, lqr, i) for i in indices)


def solve_from(
    problem: OptimalControlProblem,
    lqr: LQR,
    settings: SolverSettings,
    x0: np.ndarray,
    n_jobs: int = 1,
) -> list[tuple[Trajectory | None, float, str]]:
    """Solve the BVP from every row of ``x0`` (initial conditions chosen by the caller, not
    drawn): per row, in order, the trajectory (``None`` where the solve failed), the seconds
    it took and the failure's message (``""``)."""
    rows = [np.asarray(row, dtype=np.float64) for row in np.atleast_2d(x0)]
    if n_jobs == 1 or len(rows) <= 1:
        return [_solve_row(problem, lqr, settings, row) for row in rows]
    from joblib import Parallel, delayed

    with _workers():
        parallel = Parallel(n_jobs=n_jobs)
        return parallel(delayed(_in_worker)(_solve_row, problem, lqr, settings, r) for r in rows)


def _solve_row(
    problem: OptimalControlProblem, lqr: LQR, settings: SolverSettings, x0: np.ndarray
) -> tuple[Trajectory | None, float, str]:
    start = time.perf_counter()
    try:
        trajectory = _solver(problem, lqr, settings).solve(x0)
    except BVPFailure as exc:
        return None, time.perf_counter() - start, str(exc)
    return trajectory, time.perf_counter() - start, ""
