"""The Monte Carlo stability and optimality tests (protocol §4.3–4.4).

They read a :class:`~src.data.dataset.MonteCarloSet`: ``count`` (100) initial conditions drawn
from the problem's distribution and rescaled to ``‖x0 - x_f‖ = radius`` (1.2,
`sec: numerical semi-global stability`) and their optimal costs ``V(x0)``, a set of the
dataset cache (:func:`src.data.cache.monte_carlo_set`) solved once and shared by every
controller.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from src.data.dataset import MonteCarloSet
from src.evaluation.base import Bench, ClosedLoopTest, Outcome
from src.evaluation.pictures import final_norm_figure, trajectory_figure
from src.simulation.closed_loop import ClosedLoop
from src.simulation.events import Status
from src.simulation.simulate import simulate
from src.simulation.solution import Simulation, SimulationStats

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


@dataclass
class MonteCarlo(Outcome):
    """The Monte Carlo set's closed-loop simulation and both verdicts on it."""

    monte_carlo: MonteCarloSet
    simulation: Simulation
    stability: MonteCarloStability
    optimality: MonteCarloOptimality

    @classmethod
    def from_record(cls, monte_carlo: MonteCarloSet, record: Mapping[str, Any]) -> MonteCarlo:
        """The outcome a trial record's ``monte_carlo`` section (:meth:`record`; a trial
        record keeps the optimal costs ``V0``, not ``x0``) holds for the same set, its
        verdicts computed again; the final states are not kept there (NaN), nor the
        integrator's work (zero)."""
        x0, count = monte_carlo.x0, len(monte_carlo.x0)
        same = len(record["final_norm"]) == count
        for name, ours in (("x0", x0), ("V0", monte_carlo.V0)):
            if same and name in record:
                same = np.array_equal(np.asarray(record[name], dtype=np.float64), ours)
        if not same:
            raise ValueError("the record is of another Monte Carlo set")
        simulation = Simulation(
            x0=x0,
            x_final=np.full_like(x0, np.nan),
            t_final=np.asarray(record["t_final"], dtype=np.float64),
            cost=np.asarray(record["cost"], dtype=np.float64),
            final_norm=np.asarray(record["final_norm"], dtype=np.float64),
            status=np.asarray([Status(s).value for s in record["status"]], dtype=str),
            stats=SimulationStats(n_steps=np.zeros(count, dtype=int), seconds=0.0),
        )
        stability = monte_carlo_stability(simulation)
        optimality = monte_carlo_optimality(simulation, monte_carlo.V0, stability.stable)
        return cls(monte_carlo, simulation, stability, optimality)

    def metrics(self) -> dict[str, float]:
        mc, opt = self.stability, self.optimality
        return {
            "worst_final_norm": mc.worst_final_norm,
            "n_failed": float(mc.n_failed),
            "fraction_failed": mc.fraction_failed,
            "n_diverged": float(mc.n_diverged),
            "mc_stable": float(mc.stable),
            "mean_percent_extra_cost": opt.mean,
            "median_percent_extra_cost": opt.median,
        }

    def record(self) -> dict[str, Any]:
        """Every initial condition's ending, final norm, time, cost and extra cost."""
        sim = self.simulation
        return {
            "monte_carlo": {
                "x0": self.monte_carlo.x0,
                "status": sim.status.tolist(),
                "final_norm": sim.final_norm,
                "t_final": sim.t_final,
                "cost": sim.cost,
                "V0": self.monte_carlo.V0,
                "percent_extra_cost": self.optimality.percent_extra_cost,
            }
        }

    def pictures(self, bench: Bench, title: str) -> dict[str, Figure]:
        """``monte_carlo_final_norms.png`` and ``worst_trajectory.png`` (the initial
        condition with the largest final norm, simulated again)."""
        sim, index = self.simulation, worst_index(self.simulation.final_norm)
        return {
            "monte_carlo_final_norms.png": final_norm_figure(
                sim.final_norm, sim.status, self.stability.threshold, title
            ),
            "worst_trajectory.png": trajectory_figure(
                bench.problem,
                bench.controller,
                self.monte_carlo.x0[index],
                f"Monte Carlo IC {index}",
                bench.simulation,
                title,
            ),
        }


@dataclass(frozen=True)
class MonteCarloTest(ClosedLoopTest):
    """Protocol §4.3–4.4: the closed loop from every Monte Carlo initial condition
    (:func:`~src.simulation.simulate.simulate`), judged for stability and optimality."""

    name = "monte_carlo"
    protocol = True

    def run(self, bench: Bench, earlier: Mapping[str, Outcome]) -> MonteCarlo:
        mc, loop = bench.sets.monte_carlo, ClosedLoop.feedback(bench.problem, bench.controller)
        sim = simulate(loop, mc.x0, bench.simulation, bench.record)
        stability = monte_carlo_stability(sim)
        return MonteCarlo(mc, sim, stability, monte_carlo_optimality(sim, mc.V0, stability.stable))
