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
from src.data.solver import SolverSettings, TrajectorySolver, make_solver
from src.data.trajectory import BVPFailure, Trajectory
from src.problems.base import OptimalControlProblem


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
    """One solver per process and configuration: the direct method's NLP is built once."""
    key = (json.dumps(problem.config(), sort_keys=True), settings)
    if key not in _SOLVERS:
        _SOLVERS[key] = make_solver(problem, lqr, settings)
    return _SOLVERS[key]


def solve_one(
    problem: OptimalControlProblem,
    lqr: LQR,
    settings: SolverSettings,
    seed: int,
    split: str,
    index: int,
    max_attempts: int = 20,
    radius: float | None = None,
) -> SolvedTrajectory:
    """Draw and solve trajectory ``index``, redrawing after each failed solve.

    ``radius`` rescales each draw to ``‖x0 - x_f‖ = radius`` (the Monte Carlo set).
    """
    start = time.perf_counter()
    solver = _solver(problem, lqr, settings)
    rng = trajectory_rng(seed, split, index)
    failures: list[str] = []
    for attempt in range(max_attempts):
        if radius is None:
            x0 = problem.sample_initial_conditions(rng, 1)[0]
        else:
            x0 = problem.sample_at_norm(rng, 1, radius)[0]
        try:
            traj = solver.solve(x0)
        except BVPFailure as exc:
            failures.append(str(exc))
            continue
        return SolvedTrajectory(index, x0, traj, attempt, time.perf_counter() - start, failures)
    raise TooManyRejections(
        f"trajectory {index} of {split!r} (seed {seed}): all {max_attempts} initial conditions "
        f"failed; last: {failures[-1]}"
    )


def _limit_threads() -> None:
    """One BLAS thread per worker: the parallelism is across trajectories."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    os.environ["OMP_NUM_THREADS"] = "1"


def _solve_in_worker(*args, **kwargs) -> SolvedTrajectory:
    _limit_threads()
    return solve_one(*args, **kwargs)


def solve_many(
    problem: OptimalControlProblem,
    lqr: LQR,
    settings: SolverSettings,
    seed: int,
    split: str,
    indices: list[int],
    n_jobs: int = 1,
    radius: float | None = None,
) -> Iterator[SolvedTrajectory]:
    """Solve trajectories ``indices``, yielding them as they finish (order not guaranteed).

    ``n_jobs > 1`` spreads them over worker processes (joblib/loky); ``-1`` uses every core.
    """
    if n_jobs == 1 or len(indices) <= 1:
        for i in indices:
            yield solve_one(problem, lqr, settings, seed, split, i, radius=radius)
        return
    from joblib import Parallel, delayed

    parallel = Parallel(n_jobs=n_jobs, return_as="generator_unordered")
    yield from parallel(
        delayed(_solve_in_worker)(problem, lqr, settings, seed, split, i, radius=radius)
        for i in indices
    )
