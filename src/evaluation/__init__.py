"""The closed-loop tests (protocol §4 and beyond) as a registry (:mod:`src.evaluation.registry`):
accuracy, linear stability, Monte Carlo stability and optimality, robustness margins; a
trial's evaluation (:class:`EvaluationSpec`) runs them on one controller (:func:`evaluate`)."""

from src.evaluation.accuracy import Accuracy, accuracy
from src.evaluation.base import ClosedLoopTest, EvaluationSets, Outcome
from src.evaluation.monte_carlo import MonteCarlo, monte_carlo_optimality, monte_carlo_stability
from src.evaluation.registry import TESTS, closed_loop_test
from src.evaluation.stability import LinearStability, linear_stability
from src.evaluation.suite import EvaluationReport, EvaluationSpec, evaluate

__all__ = [
    "TESTS",
    "Accuracy",
    "ClosedLoopTest",
    "EvaluationReport",
    "EvaluationSets",
    "EvaluationSpec",
    "LinearStability",
    "MonteCarlo",
    "Outcome",
    "accuracy",
    "closed_loop_test",
    "evaluate",
    "linear_stability",
    "monte_carlo_optimality",
    "monte_carlo_stability",
]
