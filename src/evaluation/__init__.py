"""The closed-loop tests of the paper (protocol §4): accuracy, linear stability, Monte Carlo
stability and optimality, with the batched closed-loop simulator they run on."""

from src.evaluation.accuracy import Accuracy, accuracy
from src.evaluation.closed_loop import ClosedLoop
from src.evaluation.monte_carlo import monte_carlo_optimality, monte_carlo_stability
from src.evaluation.simulate import Simulation, SimulationSettings, simulate, simulate_reference
from src.evaluation.stability import LinearStability, linear_stability
from src.evaluation.suite import EvaluationReport, EvaluationSpec, evaluate

__all__ = [
    "Accuracy",
    "ClosedLoop",
    "EvaluationReport",
    "EvaluationSpec",
    "LinearStability",
    "Simulation",
    "SimulationSettings",
    "accuracy",
    "evaluate",
    "linear_stability",
    "monte_carlo_optimality",
    "monte_carlo_stability",
    "simulate",
    "simulate_reference",
]
