"""The robustness margins of one controller on one core, against its Monte Carlo test.

Times :func:`~src.evaluation.robustness.robustness_margins` with the settings of
``conf/experiment/robustness_<problem>.yaml`` for LQR and for any saved models given
(``--models``, files of ``data/models``), and, side by side on the same initial conditions,
the paper's continuous Monte Carlo simulation of the same controller, the baseline whose
machinery the bisections reuse. Where the experiment narrows the divergence ball
(``escape``), the same margins without it (the simulation's ball, ``escape: null``) are the
reference: both are timed in the same run and their margins compared. The initial
conditions are the experiment's, the first ``count`` of its Monte Carlo set, where the data
cache has it (else drawn at the Monte Carlo radius, seed 0)::

    python benchmarks/robustness.py --problem van_der_pol burgers satellite
    python benchmarks/robustness.py --problem burgers \
        --models data/models/u_qrnet-burgers-n8-*.safetensors
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from src.config import compose_config
from src.control import solve_lqr
from src.data.cache import DatasetCache, monte_carlo_set
from src.data.dataset import DatasetSpec
from src.evaluation.robustness import Margins, RobustnessTest, robustness_margins
from src.models import make_controller
from src.models.io import load_controller
from src.problems import make_problem
from src.problems.base import OptimalControlProblem
from src.run import spec_from_config
from src.runtime import limited_threads, reuse_freed_memory
from src.simulation.closed_loop import ClosedLoop, FeedbackController
from src.simulation.simulate import SimulationSettings, simulate


def experiment_initial_conditions(
    problem_name: str, cache_dir: Path
) -> tuple[OptimalControlProblem, RobustnessTest, SimulationSettings, np.ndarray, str]:
    """The problem, robustness settings, simulation settings and initial conditions of
    ``experiment=robustness_<problem>``, composed as the CLI composes them, and where the
    initial conditions come from."""
    spec = spec_from_config(compose_config("config", [f"experiment=robustness_{problem_name}"]))
    ev = spec.evaluation
    problem = make_problem(problem_name)
    data = DatasetSpec.monte_carlo(problem, ev.mc_seed, spec.solver, ev.mc_radius)
    count = ev.robustness.count
    if DatasetCache(cache_dir, data).dataset_path(ev.mc_count).exists():  # never solved here
        x0 = monte_carlo_set(cache_dir, data, ev.mc_count, progress=False).x0
        where = "its Monte Carlo set"
    else:
        rng = np.random.default_rng(0)
        x0, where = problem.sample_at_norm(rng, count, ev.mc_radius), "drawn at its MC radius"
    return problem, ev.robustness, ev.simulation, x0[:count], where


def timed(
    problem: OptimalControlProblem,
    controller: FeedbackController,
    x0: np.ndarray,
    settings: RobustnessTest,
    simulation: SimulationSettings,
) -> Margins:
    with limited_threads(1):
        return robustness_margins(problem, controller, x0, settings, simulation)


def report(
    label: str,
    problem: OptimalControlProblem,
    controller: FeedbackController,
    x0: np.ndarray,
    settings: RobustnessTest,
    simulation: SimulationSettings,
) -> None:
    """Time the Monte Carlo test, the margins and (with an escape ball) the reference."""
    with limited_threads(1):
        start = time.perf_counter()
        simulate(ClosedLoop.feedback(problem, controller), x0, simulation)
        baseline = time.perf_counter() - start
    margins = timed(problem, controller, x0, settings, simulation)
    print(
        f"{label}: {margins.seconds:.1f} s, {margins.n_simulations} simulations; its Monte "
        f"Carlo test on the same initial conditions {baseline:.2f} s "
        f"(ratio {margins.seconds / baseline:.0f}×)"
    )
    print("  " + ", ".join(f"{p} {s:.1f} s" for p, s in margins.phases.items()))
    if settings.escape is not None:
        wide_settings = dataclasses.replace(settings, escape=None)
        wide = timed(problem, controller, x0, wide_settings, simulation)
        same = wide.metrics() == {**margins.metrics(), "robustness_simulations": wide.n_simulations}
        print(
            f"  without the escape ball: {wide.seconds:.1f} s, {wide.n_simulations} simulations "
            f"(escape {settings.escape} is {wide.seconds / margins.seconds:.1f}× faster); "
            f"margins {'the same' if same else 'DIFFERENT'}"
        )
        if not same:
            for metric, value in margins.metrics().items():
                if wide.metrics()[metric] != value:
                    print(f"    {metric}: {value:.4g} (escape) vs {wide.metrics()[metric]:.4g}")
    for metric, value in margins.metrics().items():
        print(f"  {metric:32s} {value:.4g}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", nargs="+", default=["van_der_pol", "burgers"])
    parser.add_argument(
        "--models", nargs="*", default=[], type=Path, help="saved models (data/models) to time"
    )
    parser.add_argument("--cache-dir", default=Path("data/cache"), type=Path)
    args = parser.parse_args()
    reuse_freed_memory()
    for name in args.problem:
        problem, settings, simulation, x0, where = experiment_initial_conditions(
            name, args.cache_dir
        )
        print(f"{name}: {len(x0)} initial conditions ({where}), one core")
        lqr = solve_lqr(problem)
        report("  LQR", problem, make_controller("lqr", problem, lqr), x0, settings, simulation)
        for path in args.models:
            arch, model_problem = path.name.split("-")[:2]
            if model_problem == name:
                model = load_controller(path, problem, arch=arch)
                report(f"  {path.stem}", problem, model, x0, settings, simulation)


if __name__ == "__main__":
    main()
