"""The open-loop solve from a neighbour's trajectory against the solve from LQR's closed loop.

The worst-case search (:mod:`src.analysis.section5.worst_case`) may start each solve from the
nearest trajectory it has solved (``solve_and_score(..., warm_start=True)``). This times
both starts, side by side, from the same initial conditions: pairs of points on the sphere
whose sampler coefficients differ by ``step`` (a fraction of the coefficient box, Gaussian),
and prints the seconds and Newton iterations of each start, their ratio, and the largest
relative difference of ``V(x0)`` (the same optimum either way)::

    python benchmarks/warm_start.py --problem burgers --steps 0.02 0.05 0.2
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import time

import numpy as np

from src.analysis.section5.worst_case import on_sphere
from src.config import solver_settings
from src.control import solve_lqr
from src.data.solver import make_solver
from src.problems import make_problem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default="van_der_pol")
    parser.add_argument("--steps", type=float, nargs="+", default=[0.02, 0.05, 0.2])
    parser.add_argument("--pairs", type=int, default=4)
    parser.add_argument("--radius", type=float, default=1.0)
    args = parser.parse_args()
    problem = make_problem(args.problem)
    lqr = solve_lqr(problem)
    solver = make_solver(problem, lqr, solver_settings(args.problem))
    bounds = problem.sampler_bounds()
    width = bounds[:, 1] - bounds[:, 0]
    print(f"{args.problem}, {args.pairs} pairs per step on the sphere of radius {args.radius}")
    print(
        f"{'step':>6} {'LQR start s':>12} {'newton':>7} {'neighbour s':>12} {'newton':>7} "
        f"{'ratio':>6} {'max |ΔV|/V':>11}"
    )
    for step in args.steps:
        rng = np.random.default_rng(0)
        seconds, newton, dv = np.zeros(2), np.zeros(2, dtype=int), 0.0
        for _ in range(args.pairs):
            c = rng.uniform(bounds[:, 0], bounds[:, 1])
            neighbour = solver.solve(on_sphere(problem, c, args.radius))
            x0 = on_sphere(problem, c + step * width * rng.standard_normal(c.shape), args.radius)
            solved = []
            for i, guess in enumerate((None, neighbour)):
                start = time.perf_counter()
                solved.append(solver.solve(x0, guess=guess))
                seconds[i] += time.perf_counter() - start
                newton[i] += solved[-1].info["newton_iterations"]
            dv = max(dv, abs(solved[1].V[0] - solved[0].V[0]) / solved[0].V[0])
        print(
            f"{step:>6g} {seconds[0]:>12.2f} {newton[0]:>7d} {seconds[1]:>12.2f} "
            f"{newton[1]:>7d} {seconds[1] / seconds[0]:>6.2f} {dv:>11.1e}"
        )


if __name__ == "__main__":
    main()
