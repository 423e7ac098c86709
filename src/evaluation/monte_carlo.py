"""The Monte Carlo stability and optimality tests (protocol §4.3–4.4).

They read a :class:`~src.data.dataset.MonteCarloSet`: ``count`` (100) initial conditions drawn
from the problem's distribution and rescaled to ``‖x0 - x_f‖ = radius`` (1.2,
`sec: numerical semi-global stability`) and their optimal costs ``V(x0)``, a set of the
dataset cache (:func:`src.data.cache.monte_carlo_set`) solved once and shared by every
controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from src.evaluation.simulate import Simulation

#: The worst-case final norm below which a controller counts as stable (protocol §4.3).
STABILITY_THRESHOLD = 1e-3


def worst_index(final_norm: Any) -> int:
    """The Monte Carlo initial condition with the largest final norm (a NaN one, from a
    failed integration, counting as the largest)."""
    norms = np.asarray(final_norm, dtype=float)
    return int(np.argmax(np.where(np.isnan(norms), np.inf, norms)))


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
