"""The worst-case error search (src/analysis/section5/worst_case.py): it stays on the sphere,
finds a known maximum, spends at most its budget, and every trajectory it solves is accepted
data."""

import numpy as np
import pytest

from src.analysis.section5.worst_case import (
    on_sphere,
    sample,
    search,
    solve_and_score,
    trajectory_error,
)
from src.config import solver_settings
from src.control import solve_lqr
from src.data.checks import trajectory_failures
from src.data.solver import make_solver
from src.data.trajectory import lqr_closed_loop_control
from src.problems import make_problem


def _recorded(objective):
    def evaluate(x0, seen):
        return objective(x0)

    return evaluate


@pytest.mark.parametrize("name", ["van_der_pol", "burgers"])
def test_the_sampler_coefficients_give_the_sampler_and_the_sphere(name, rng):
    problem = make_problem(name)
    bounds = problem.sampler_bounds()
    c = rng.uniform(bounds[:, 0], bounds[:, 1], size=(5, len(bounds)))
    x = problem.from_coefficients(c)
    assert x.shape == (5, problem.n_states)
    drawn = problem.sample_initial_conditions(np.random.default_rng(3), 4)
    assert np.all(np.isfinite(drawn))
    for row in c:
        assert problem.norm(on_sphere(problem, row, 0.7))[0] == pytest.approx(0.7, rel=1e-13)
    assert on_sphere(problem, np.zeros(len(bounds)), 0.7) is None


def test_the_search_finds_a_known_maximum_on_the_sphere_within_its_budget():
    problem = make_problem("van_der_pol")
    target = 1.2 * np.array([np.cos(2.0), np.sin(2.0)])  # on the sphere of radius 1.2
    objective = _recorded(lambda x0: -float(np.linalg.norm(x0 - target)))
    found = search(problem, objective, radius=1.2, budget=205, seed=0)  # not whole generations
    assert len(found.evaluations.values) == 205
    norms = problem.norm(np.stack(found.evaluations.x0))
    np.testing.assert_allclose(norms, 1.2, rtol=1e-13)  # never off the sphere
    assert found.largest > -1e-2  # within 1e-2 of the maximum, 0
    sampled = sample(problem, objective, radius=1.2, budget=200, seed=0)
    assert len(sampled.evaluations.values) == 200
    np.testing.assert_allclose(problem.norm(np.stack(sampled.evaluations.x0)), 1.2, rtol=1e-13)
    best = sampled.evaluations.running_best()
    assert np.all(np.diff(best) >= 0) and best[-1] == sampled.largest


def test_in_ten_dimensions_the_search_beats_sampling_on_a_narrow_peak():
    """Burgers' 10 coefficients: g peaks at one initial condition (an angle of 0 to a fixed
    direction); sampling at the same budget comes nowhere near."""
    problem = make_problem("burgers")
    k = np.arange(1, problem.n_modes + 1)
    peak = problem.from_coefficients(((-1.0) ** k / k)[None, :])[0]
    peak = peak / problem.norm(peak)[0]

    def cosine(x0):
        e = x0 - problem.x_f
        return float(np.sum(problem.weights * e * peak) / problem.norm(x0)[0])

    found = search(problem, _recorded(cosine), radius=1.0, budget=600, seed=1)
    sampled = sample(problem, _recorded(cosine), radius=1.0, budget=600, seed=1)
    np.testing.assert_allclose(problem.norm(np.stack(found.evaluations.x0)), 1.0, rtol=1e-13)
    assert found.largest > 0.99 and sampled.largest < found.largest


def test_every_solved_trajectory_is_accepted_data_and_scored_along_itself():
    problem = make_problem("van_der_pol")
    lqr = solve_lqr(problem)
    solver = make_solver(problem, lqr, solver_settings("van_der_pol"))
    controller = trajectory_error(lambda x: lqr_closed_loop_control(problem, lqr, x))
    objective = solve_and_score(solver, controller)
    found = search(problem, objective, radius=1.0, budget=12, seed=0)
    seen = found.evaluations
    assert len(seen.trajectories) + seen.failures == len(seen.values) <= 12
    solved = iter(seen.trajectories)
    for x0, value in zip(seen.x0, seen.values, strict=True):
        if not np.isfinite(value):
            continue
        trajectory = next(solved)
        assert trajectory_failures(problem, trajectory, x0, trajectory.info["J_lqr"]) == []
        u_lqr = lqr_closed_loop_control(problem, lqr, trajectory.x)
        assert value == np.linalg.norm(u_lqr - trajectory.u, axis=1).max()
    # a warm start from a neighbour's trajectory reaches the same optimum as LQR's start
    near = seen.trajectories[0]
    x0 = on_sphere(problem, near.x[0] + np.array([0.02, -0.03]), 1.0)
    warm = solve_and_score(solver, controller, warm_start=True)(x0, seen)
    assert seen.trajectories[-1].V[0] == pytest.approx(solver.solve(x0).V[0], rel=1e-8)
    assert warm == pytest.approx(controller(seen.trajectories[-1]), rel=0)
