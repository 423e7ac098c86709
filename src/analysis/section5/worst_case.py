"""Worst-case control error: a global search over initial conditions on a sphere, against
random sampling at the same budget (`sec: main probability result`: "optimization-based
search should beat random sampling in high dimension").

The search space is the box of the problem's sampler coefficients
(:meth:`OptimalControlProblem.sampler_bounds`); a point ``c`` of it is the initial condition
``x0 = x_f + r e / ‖e‖``, ``e = x(c) - x_f`` with ``x(c)`` :meth:`from_coefficients`, so every
evaluation lies on the sphere ``‖x0 - x_f‖ = r`` exactly. An evaluation solves the open-loop
problem from ``x0`` (the data generator's solver and checks) and returns the controller's
largest error ``max_t ‖û(x*(t)) - u*(t)‖₂`` along the optimal trajectory; each solved
trajectory is kept. The budget counts solves: scipy's ``differential_evolution`` stops at the
generation where it is spent, and evaluations past it are not solved.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from src.data.solver import TrajectorySolver
from src.data.trajectory import BVPFailure, Trajectory
from src.problems.base import OptimalControlProblem

#: A coefficient vector whose initial condition is nearer ``x_f`` than this has no direction.
_DEGENERATE = 1e-12


def on_sphere(
    problem: OptimalControlProblem, coefficients: np.ndarray, radius: float
) -> np.ndarray | None:
    """The initial condition of ``coefficients`` rescaled to ``‖x0 - x_f‖ = radius``
    (``None`` where ``x(c) = x_f``)."""
    x = problem.from_coefficients(coefficients)[0]
    norm = float(problem.norm(x)[0])
    if norm < _DEGENERATE:
        return None
    return problem.x_f + (x - problem.x_f) * (radius / norm)


@dataclass
class Evaluations:
    """What a search or a sampling evaluated: the initial conditions, the objective's value at
    each (``-inf`` where the solve failed), and the solved trajectories kept."""

    x0: list[np.ndarray] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    trajectories: list[Trajectory] = field(default_factory=list)
    failures: int = 0

    @property
    def best(self) -> tuple[float, np.ndarray]:
        """The largest value found and its initial condition."""
        i = int(np.argmax(self.values))
        return self.values[i], self.x0[i]

    def running_best(self) -> np.ndarray:
        """The largest value after each evaluation."""
        return np.maximum.accumulate(np.asarray(self.values, dtype=float))


@dataclass(frozen=True)
class WorstCase:
    """The worst-case search on ``radius`` with ``budget`` evaluations, ``method`` ``search``
    (differential evolution) or ``sampling`` (the sampler's distribution on the sphere)."""

    method: str
    radius: float
    budget: int
    evaluations: Evaluations

    @property
    def largest(self) -> float:
        return self.evaluations.best[0]


def trajectory_error(
    control: Callable[[np.ndarray], np.ndarray],
) -> Callable[[Trajectory], float]:
    """``max_t ‖û(x*(t)) - u*(t)‖₂`` of a solved trajectory, for the controller ``control``."""

    def error(trajectory: Trajectory) -> float:
        return float(np.linalg.norm(control(trajectory.x) - trajectory.u, axis=1).max())

    return error


def solve_and_score(
    solver: TrajectorySolver, score: Callable[[Trajectory], float], warm_start: bool = False
) -> Callable[[np.ndarray, Evaluations], float]:
    """An objective of ``x0``: solve from it, keep the trajectory, return ``score`` of it;
    ``-inf`` where the solve fails. With ``warm_start`` the solve starts from the nearest
    kept trajectory instead of LQR's closed loop: off by default, since a search's
    neighbours are seldom near enough to pay (``benchmarks/warm_start.py``)."""

    def evaluate(x0: np.ndarray, seen: Evaluations) -> float:
        guess = None
        if warm_start and seen.trajectories:
            starts = np.stack([t.x[0] for t in seen.trajectories])
            guess = seen.trajectories[int(np.argmin(np.linalg.norm(starts - x0, axis=1)))]
        try:
            trajectory = solver.solve(x0, guess=guess)
        except BVPFailure:
            seen.failures += 1
            return float("-inf")
        seen.trajectories.append(trajectory)
        return score(trajectory)

    return evaluate


def search(
    problem: OptimalControlProblem,
    objective: Callable[[np.ndarray, Evaluations], float],
    radius: float,
    budget: int,
    seed: int,
    popsize: int = 5,
) -> WorstCase:
    """Maximise ``objective`` on the sphere by differential evolution over the sampler's
    coefficients, at most ``budget`` evaluations."""
    if budget < 1:
        raise ValueError(f"budget: must be a positive integer, got {budget}")
    bounds = problem.sampler_bounds()
    seen = Evaluations()

    def minimised(c: np.ndarray) -> float:
        if len(seen.values) >= budget:
            return 0.0  # spent: not solved, and the callback ends the search
        x0 = on_sphere(problem, c, radius)
        if x0 is None:
            return 0.0
        value = objective(x0, seen)
        seen.x0.append(x0)
        seen.values.append(value)
        return -value if np.isfinite(value) else np.inf

    population = max(1, popsize) * len(bounds)
    scipy.optimize.differential_evolution(
        minimised,
        bounds,
        maxiter=max(1, budget // population),
        popsize=max(1, popsize),
        seed=seed,
        polish=False,
        init="latinhypercube",
        tol=0.0,
        callback=lambda *args, **kwargs: len(seen.values) >= budget,
    )
    return WorstCase("search", float(radius), int(budget), seen)


def sample(
    problem: OptimalControlProblem,
    objective: Callable[[np.ndarray, Evaluations], float],
    radius: float,
    budget: int,
    seed: int,
) -> WorstCase:
    """``objective`` at ``budget`` initial conditions of the problem's distribution rescaled
    to the sphere (as the Monte Carlo set is drawn)."""
    rng = np.random.default_rng(seed)
    seen = Evaluations()
    for x0 in problem.sample_at_norm(rng, budget, radius):
        value = objective(x0, seen)
        seen.x0.append(x0)
        seen.values.append(value)
    return WorstCase("sampling", float(radius), int(budget), seen)
