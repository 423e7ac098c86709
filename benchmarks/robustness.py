"""The robustness margins of one controller on one core, against its Monte Carlo test.

Times :func:`~src.evaluation.robustness.robustness_margins` with the settings of
``conf/experiment/robustness_<problem>.yaml`` for LQR (no training needed; a trained model's
searches take about as many simulations), and, side by side on the same initial conditions,
the paper's continuous Monte Carlo simulation of the same controller, the baseline whose
machinery the bisections reuse. Prints the seconds, the number of simulations, their ratio
and the margins::

    python benchmarks/robustness.py --problem van_der_pol burgers satellite
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from src.config import compose_config
from src.control import solve_lqr
from src.evaluation.closed_loop import ClosedLoop
from src.evaluation.robustness import RobustnessSettings, robustness_margins
from src.evaluation.simulate import SimulationSettings, simulate
from src.models import make_controller
from src.problems import make_problem
from src.run import spec_from_config
from src.runtime import limited_threads, reuse_freed_memory


def experiment_settings(problem: str) -> tuple[RobustnessSettings, float, SimulationSettings]:
    """The robustness settings of ``experiment=robustness_<problem>``, composed as the CLI
    composes them, with its Monte Carlo radius and simulation settings."""
    config = compose_config("config", [f"experiment=robustness_{problem}"])
    evaluation = spec_from_config(config).evaluation
    return evaluation.robustness, evaluation.mc_radius, evaluation.simulation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", nargs="+", default=["van_der_pol", "burgers"])
    args = parser.parse_args()
    reuse_freed_memory()
    for name in args.problem:
        problem = make_problem(name)
        lqr = solve_lqr(problem)
        controller = make_controller("lqr", problem, lqr)
        settings, radius, simulation = experiment_settings(name)
        x0 = problem.sample_at_norm(np.random.default_rng(0), settings.count, radius)
        with limited_threads(1):
            start = time.perf_counter()
            simulate(ClosedLoop.feedback(problem, controller), x0, simulation)
            baseline = time.perf_counter() - start
            margins = robustness_margins(
                problem, controller, x0, settings, progress=lambda m: print(f"  … {m}")
            )
        print(
            f"{name}: robustness margins of LQR from {settings.count} initial conditions, one "
            f"core: {margins.seconds:.1f} s, {margins.n_simulations} simulations; the Monte "
            f"Carlo test of the same: {baseline:.2f} s (ratio {margins.seconds / baseline:.0f}×)"
        )
        for phase, seconds in margins.phases.items():
            print(f"  {phase:44s} {seconds:7.1f} s")
        for metric, value in margins.metrics().items():
            print(f"  {metric:32s} {value:.4g}")


if __name__ == "__main__":
    main()
