"""δ_N and its convergence (`lemma: maximum estimate`) on errors with a known law."""

import numpy as np
import pytest

from src.analysis.section5.max_error import (
    exceedance,
    max_error_curve,
    nested_maxima,
    ultimate_bound_test,
)


@pytest.fixture(scope="module")
def uniform_errors():
    """g(x) = x with x uniform on [0, 1]: δ = 1, δ_N has the law P(δ_N ≤ t) = t^N and
    F(δ, ε) = 1 - ε."""
    return np.random.default_rng(7).uniform(0.0, 1.0, 200_000)


def test_delta_n_of_nested_samples_never_decreases(uniform_errors):
    maxima = nested_maxima(uniform_errors[:1000])
    assert np.all(np.diff(maxima) >= 0)
    assert all(maxima[n - 1] == uniform_errors[:n].max() for n in (1, 10, 999))


def test_the_curve_follows_the_law_of_the_maximum(uniform_errors, rng):
    counts = np.array([1, 10, 100, 1000])
    curve = max_error_curve(uniform_errors, counts, rng, n_orders=400, level=0.9)
    assert curve.unit == "points" and curve.total == uniform_errors.size
    # quantile q of δ_N is q^(1/N)
    for quantile, estimate in ((0.5, curve.median), (0.05, curve.low), (0.95, curve.high)):
        assert np.allclose(estimate, quantile ** (1.0 / counts), atol=0.04)
    assert np.all(np.diff(curve.median) >= 0) and curve.median[-1] > 0.99


def test_the_trajectory_curve_draws_whole_trajectories(uniform_errors):
    errors = uniform_errors[:600]
    groups = np.repeat(np.arange(100), 6)
    curve = max_error_curve(errors, [1, 50, 100], np.random.default_rng(3), groups=groups)
    per_trajectory = errors.reshape(100, 6).max(axis=1)
    same = max_error_curve(per_trajectory, [1, 50, 100], np.random.default_rng(3))
    assert curve.unit == "trajectories" and curve.total == 100
    assert np.array_equal(curve.median, same.median) and np.array_equal(curve.high, same.high)
    assert curve.median[-1] == errors.max()
    with pytest.raises(ValueError, match="counts"):
        max_error_curve(errors, [101], np.random.default_rng(3), groups=groups)


def test_the_empirical_f_and_the_probability_of_the_proposition(uniform_errors):
    n = uniform_errors.size
    for epsilon in (0.01, 0.1, 0.5):
        assert exceedance(uniform_errors, 1.0, epsilon) == pytest.approx(
            1.0 - epsilon, abs=4 * np.sqrt(epsilon * (1 - epsilon) / n)
        )
    sample = uniform_errors[:50]
    test = ultimate_bound_test(sample, delta_plus=1.2)
    assert test.conclusive and test.delta_n == sample.max()
    assert test.epsilon_n == pytest.approx(1.2 - sample.max())
    assert test.probability == 1.0 - exceedance(sample, sample.max(), test.epsilon_n) ** 50
    searched = ultimate_bound_test(sample, delta_plus=1.2, delta_hat=1.19)
    assert searched.exceedance == exceedance(sample, 1.19, searched.epsilon_n)
    assert searched.probability < test.probability
    # δ_N ≥ δ⁺: the proposition says nothing
    inconclusive = ultimate_bound_test(sample, delta_plus=0.5)
    assert not inconclusive.conclusive and inconclusive.probability == 0.0
    assert inconclusive.ratio == pytest.approx(sample.max() / 0.5)


@pytest.mark.parametrize("problem", ["burgers", "van_der_pol", "satellite"])
def test_every_section_5_experiment_composes_with_known_settings(problem):
    """``python -m src.analysis.section5 experiment=ultimate_bound_<problem>``: what the
    experiment brings from its sweep is known to the CLI, and its settings are valid."""
    from src.analysis.section5.inputs import MaxErrorConfig
    from src.config import compose_config, config_dict
    from src.settings import top_level_settings

    params = config_dict(compose_config("max_error", [f"experiment=ultimate_bound_{problem}"]))
    assert top_level_settings(MaxErrorConfig, params).radii
