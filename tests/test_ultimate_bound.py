"""δ⁺ of `lemma: ultimate boundedness`: the constants against their closed forms."""

import numpy as np
import pytest
import scipy.linalg
from linear_quadratic import LinearQuadratic

from src.analysis.section5.bound import (
    decrease_rates,
    norm_gram,
    running_minimum,
    ultimate_bound,
)
from src.control import solve_lqr
from src.problems import make_problem

WEIGHTS = np.array([0.5, 2.0, 1.0])


def _in_ball(problem, rng, count, radius):
    e = rng.standard_normal((count, problem.n_states))
    scale = radius * rng.uniform(0.05, 1.0, count) / problem.norm(problem.x_f + e)
    return problem.x_f + e * scale[:, None]


def test_the_gram_matrix_of_each_problem_norm():
    burgers = make_problem("burgers", n_states=8)
    assert np.allclose(norm_gram(burgers), np.diag(burgers.weights), rtol=0, atol=1e-15)
    assert np.allclose(norm_gram(make_problem("van_der_pol")), np.eye(2), rtol=0, atol=1e-15)
    assert np.allclose(norm_gram(LinearQuadratic(WEIGHTS)), np.diag(WEIGHTS), atol=1e-15)


def test_a_norm_without_an_inner_product_is_refused():
    problem = LinearQuadratic()
    problem.norm = lambda x: np.abs(np.atleast_2d(x)).max(axis=1)
    with pytest.raises(ValueError, match="not an inner-product norm"):
        norm_gram(problem)


def test_delta_plus_of_a_linear_quadratic_problem_is_its_closed_form(rng):
    """Under LQR, -dW/dt = eᵀ(Q + KᵀRK)e: k3 = λ_min(Q + KᵀRK, G), attained along its
    eigenvector; k1, k2 = λ_min, λ_max(P, G); L_u = sqrt(λ_max(BᵀGB))."""
    problem = LinearQuadratic(WEIGHTS)
    lqr = solve_lqr(problem)
    gram = np.diag(WEIGHTS)
    decrease = lqr.Q + lqr.K.T @ lqr.R @ lqr.K
    rate_values, rate_vectors = scipy.linalg.eigh(decrease, gram)
    radius = 1.5
    x = _in_ball(problem, rng, 500, radius)
    slowest = rate_vectors[:, 0] * 0.7 * radius / problem.norm(rate_vectors[:, 0])[0]
    x = np.vstack([x, slowest])
    bound = ultimate_bound(problem, lqr, x, lqr.control(x), radius)
    p_values = scipy.linalg.eigvalsh(lqr.P, gram)
    k1, k2, k3 = p_values[0], p_values[-1], rate_values[0]
    lipschitz = np.sqrt(np.linalg.eigvalsh(lqr.B.T @ gram @ lqr.B)[-1])
    assert bound.k1 == pytest.approx(k1, rel=1e-12)
    assert bound.k2 == pytest.approx(k2, rel=1e-12)
    assert bound.k4 == pytest.approx(2 * k2, rel=1e-12)
    assert bound.k3 == pytest.approx(k3, rel=1e-10)
    assert np.allclose(bound.k3_point, slowest)
    assert bound.lipschitz_u == pytest.approx(lipschitz, rel=1e-12)
    assert bound.n_samples == 501
    theta = 0.3
    expected = theta * k3 / (lipschitz * 2 * k2) * np.sqrt(k1 / k2) * radius
    assert bound.delta_plus(theta) == pytest.approx(expected, rel=1e-10)
    assert bound.covered_radius == pytest.approx(radius * np.sqrt(k1 / k2), rel=1e-12)
    assert bound.bound(bound.delta_plus(theta), theta) == pytest.approx(radius)
    # every sample's rate is an upper bound on k3, and the estimate falls with more samples
    rates = decrease_rates(problem, lqr, x, lqr.control(x))
    assert rates.min() >= k3 * (1 - 1e-10)
    estimates = running_minimum(rates, [1, 10, 100, 501])
    assert np.all(np.diff(estimates) <= 0) and estimates[-1] == pytest.approx(k3, rel=1e-10)


def test_samples_outside_the_ball_or_at_the_goal_do_not_count(rng):
    problem = LinearQuadratic()
    lqr = solve_lqr(problem)
    inside = _in_ball(problem, rng, 20, 1.0)
    outside = inside * (2.0 / problem.norm(inside))[:, None]
    x = np.vstack([inside, outside, problem.x_f])
    bound = ultimate_bound(problem, lqr, x, lqr.control(x), 1.0)
    assert bound.n_samples == 20
    with pytest.raises(ValueError, match="no optimal sample inside"):
        ultimate_bound(problem, lqr, outside, lqr.control(outside), 1.0)


def test_no_lyapunov_decrease_guarantees_nothing(rng):
    """A control under which W does not decrease everywhere (LQR's gain with the wrong sign,
    ×100) gives k3 ≤ 0: δ⁺ = 0 and an infinite ultimate bound."""
    problem = LinearQuadratic()
    lqr = solve_lqr(problem)
    x = _in_ball(problem, rng, 50, 1.0)
    bound = ultimate_bound(problem, lqr, x, -100.0 * lqr.control(x), 1.0)
    assert bound.k3 <= 0.0
    assert bound.delta_plus(0.5) == 0.0 and bound.bound(0.1) == float("inf")
    with pytest.raises(ValueError, match="theta"):
        bound.delta_plus(1.0)
