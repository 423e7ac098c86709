"""The Monte Carlo set and the Monte Carlo stability and optimality tests (protocol §4.3–4.4).

The set is ``count`` (100) initial conditions drawn from the problem's distribution and
rescaled to ``‖x0 - x_f‖ = radius`` (1.2, `sec: numerical semi-global stability`), solved by
the BVP for their optimal costs ``V(x0)``. It is a data set of the dataset cache (split
``montecarlo``, the radius in its key), so it is solved once, shared by every controller, and
the same seed gives the same set.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from src.data.cache import Dataset, DatasetCache
from src.data.indirect import IndirectSettings
from src.data.solver import SolverSettings
from src.evaluation.simulate import Simulation
from src.problems.base import OptimalControlProblem

MONTE_CARLO_SPLIT = "montecarlo"
#: The worst-case final norm below which a controller counts as stable (protocol §4.3).
STABILITY_THRESHOLD = 1e-3


@dataclass
class MonteCarloSet:
    """Initial conditions ``x0`` ``(count, n)`` and their optimal costs ``V0`` ``(count,)``."""

    x0: np.ndarray
    V0: np.ndarray
    radius: float
    seed: int
    path: Path | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dataset(cls, dataset: Dataset, radius: float, seed: int, path=None) -> MonteCarloSet:
        """``V(x0)`` is the first sample (``t = 0``) of each trajectory."""
        _, first = np.unique(dataset.traj, return_index=True)
        if not np.allclose(dataset.t[first], 0.0) or not np.allclose(dataset.x[first], dataset.x0):
            raise ValueError("the Monte Carlo data set does not start at its initial conditions")
        return cls(dataset.x0, dataset.V[first], float(radius), int(seed), path, dataset.metadata)


def worst_index(final_norm: Any) -> int:
    """The Monte Carlo initial condition with the largest final norm (a NaN one, from a
    failed integration, counting as the largest)."""
    norms = np.asarray(final_norm, dtype=float)
    return int(np.argmax(np.where(np.isnan(norms), np.inf, norms)))


def monte_carlo_set(
    problem: OptimalControlProblem,
    cache_dir: str | Path,
    seed: int = 0,
    count: int = 100,
    radius: float = 1.2,
    settings: SolverSettings | None = None,
    n_jobs: int = 1,
    progress: bool = True,
) -> MonteCarloSet:
    """The Monte Carlo set from the dataset cache under ``cache_dir``, solved where missing
    (``settings``: the solver's; default the generic indirect settings)."""
    cache = DatasetCache(
        cache_dir, problem, MONTE_CARLO_SPLIT, seed, settings or IndirectSettings(), radius=radius
    )
    dataset, path = cache.get(count, n_jobs=n_jobs, progress=progress)
    return MonteCarloSet.from_dataset(dataset, radius, seed, path)


@dataclass
class MonteCarloStability:
    """``worst_final_norm = max_i ‖x(t_f; x0_i)‖``; a trajectory failed if its final norm is
    not below ``threshold``; ``stable`` iff none failed (protocol §4.3)."""

    worst_final_norm: float
    n_failed: int
    fraction_failed: float
    n_diverged: int
    stable: bool
    threshold: float


def monte_carlo_stability(
    simulation: Simulation, threshold: float = STABILITY_THRESHOLD
) -> MonteCarloStability:
    """The stability verdict of a Monte Carlo simulation."""
    final = np.where(np.isfinite(simulation.final_norm), simulation.final_norm, np.inf)
    failed = ~(final < threshold)
    worst = float(np.max(final))
    return MonteCarloStability(
        worst_final_norm=worst,
        n_failed=int(failed.sum()),
        fraction_failed=float(failed.mean()),
        n_diverged=int(simulation.diverged.sum()),
        stable=bool(not failed.any()),
        threshold=float(threshold),
    )


@dataclass
class MonteCarloOptimality:
    """Percent extra cost ``100·(J - V(x0))/V(x0)`` per trajectory, with its mean and median;
    the summary statistics are NaN for an unstable controller (its costs may be unbounded)."""

    percent_extra_cost: np.ndarray
    mean: float
    median: float


def monte_carlo_optimality(
    simulation: Simulation, V0: np.ndarray, stable: bool
) -> MonteCarloOptimality:
    """Accumulated costs against the optimal costs ``V0`` (protocol §4.4)."""
    V0 = np.asarray(V0, dtype=np.float64)
    if V0.shape != simulation.cost.shape:
        raise ValueError(f"{V0.shape[0]} optimal costs for {simulation.cost.shape[0]} simulations")
    percent = 100.0 * (simulation.cost - V0) / V0
    if not stable:
        return MonteCarloOptimality(percent, np.nan, np.nan)
    return MonteCarloOptimality(percent, float(np.mean(percent)), float(np.median(percent)))
