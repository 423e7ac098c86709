"""All four closed-loop tests of protocol §4 on one controller, timed, as one report; with
``EvaluationSpec.robustness``, the robustness margins of :mod:`src.evaluation.robustness` too."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from src.data.dataset import MonteCarloSet
from src.evaluation.accuracy import Accuracy, accuracy
from src.evaluation.closed_loop import ClosedLoop
from src.evaluation.monte_carlo import (
    MonteCarloOptimality,
    MonteCarloStability,
    monte_carlo_optimality,
    monte_carlo_stability,
)
from src.evaluation.robustness import Margins, RobustnessSettings, robustness_margins
from src.evaluation.simulate import Simulation, SimulationSettings, simulate
from src.evaluation.stability import LinearStability, linear_stability
from src.models.base import Controller
from src.problems.base import OptimalControlProblem
from src.settings import check_fields, require


@dataclass(frozen=True)
class EvaluationSpec:
    """The evaluation sets (protocol §2, §4): a test set of ``test_ntraj`` trajectories and
    the Monte Carlo set of ``mc_count`` initial conditions at ``‖x0 - x_f‖ = mc_radius``;
    ``robustness``: the margins' search (``None``, the paper's protocol: no margins)."""

    config_path: ClassVar[str] = "eval"

    test_ntraj: int = 400
    test_seed: int = 0
    mc_count: int = 100
    mc_radius: float = 1.2
    mc_seed: int = 0
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    robustness: RobustnessSettings | None = None

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.test_ntraj >= 1, self, "test_ntraj", "must be at least 1")
        require(self.mc_count >= 1, self, "mc_count", "must be at least 1")
        require(self.mc_radius > 0, self, "mc_radius", "must be positive")
        require(self.test_seed >= 0, self, "test_seed", "must be non-negative")
        require(self.mc_seed >= 0, self, "mc_seed", "must be non-negative")
        if not isinstance(self.simulation, SimulationSettings):
            raise TypeError("EvaluationSpec.simulation must be SimulationSettings")
        if not isinstance(self.robustness, RobustnessSettings | None):
            raise TypeError("EvaluationSpec.robustness must be RobustnessSettings or None")


@dataclass
class EvaluationReport:
    """What the paper measures on a controller (`sec: numerical results`)."""

    accuracy: Accuracy
    linear: LinearStability
    simulation: Simulation
    stability: MonteCarloStability
    optimality: MonteCarloOptimality
    seconds: dict[str, float] = field(default_factory=dict)
    margins: Margins | None = None

    def metrics(self) -> dict[str, float]:
        """Flat scalar metrics, named for logging (NaN where a test does not apply)."""
        lin, mc, opt = self.linear, self.stability, self.optimality
        return {
            **self.accuracy.to_dict(),
            "equilibrium_distance": lin.distance,
            "equilibrium_residual": lin.residual,
            "equilibrium_converged": float(lin.converged),
            "max_real_eigenvalue": lin.max_real,
            "locally_stable": float(lin.stable),
            "worst_final_norm": mc.worst_final_norm,
            "n_failed": float(mc.n_failed),
            "fraction_failed": mc.fraction_failed,
            "n_diverged": float(mc.n_diverged),
            "mc_stable": float(mc.stable),
            "mean_percent_extra_cost": opt.mean,
            "median_percent_extra_cost": opt.median,
            **(self.margins.metrics() if self.margins is not None else {}),
            **{f"seconds_{name}": value for name, value in self.seconds.items()},
        }


def evaluate(
    problem: OptimalControlProblem,
    controller: Controller,
    test_set,
    monte_carlo: MonteCarloSet,
    settings: SimulationSettings | None = None,
    record: bool = False,
    robustness: RobustnessSettings | None = None,
) -> EvaluationReport:
    """Test accuracy, linear stability, Monte Carlo stability and optimality of ``controller``,
    and its robustness margins from the Monte Carlo set where ``robustness`` is given.

    ``record`` keeps the Monte Carlo trajectories (for plots).
    """
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    acc = accuracy(controller, test_set)
    seconds["accuracy"] = time.perf_counter() - start
    start = time.perf_counter()
    lin = linear_stability(problem, controller)
    seconds["linear_stability"] = time.perf_counter() - start
    start = time.perf_counter()
    sim = simulate(ClosedLoop.feedback(problem, controller), monte_carlo.x0, settings, record)
    seconds["monte_carlo"] = time.perf_counter() - start
    stab = monte_carlo_stability(sim)
    opt = monte_carlo_optimality(sim, monte_carlo.V0, stab.stable)
    margins = None
    if robustness is not None:
        margins = robustness_margins(
            problem, controller, monte_carlo.x0, robustness, settings, linear=lin
        )
        seconds["robustness"] = margins.seconds
    seconds["total"] = float(np.sum(list(seconds.values())))
    return EvaluationReport(acc, lin, sim, stab, opt, seconds, margins)
