"""The maximum control error and its estimate: ``δ`` (`eq: true control error`), ``δ_N``
(`eq: max L2`), how ``δ_N`` converges (`lemma: maximum estimate`) and the probability of
`prop: ultimate bound probability`.

``δ_N`` of a test set of ``N`` points is the largest of their errors
``g(x) = ‖û(x) - u*(x)‖₂``. Its distribution over test sets of size ``N`` is estimated by
subsampling the test set at hand: along a random order of its points (or of its whole
trajectories, whose points are correlated) the running maximum is ``δ_N`` of a random
``N``-subset, for every ``N`` at once and nested; many orders give bands. ``F(δ̂, ε)``
(`eq: general F (eps) control`) is the fraction of test points whose error is more than
``ε`` below ``δ̂``, the best available estimate of ``δ``, and ``P = 1 - F^N``
(`eq: P (delta N)`) the probability that ``N`` independent points come within ``ε`` of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def nested_maxima(errors: np.ndarray) -> np.ndarray:
    """``δ_N`` of the first ``N`` errors, ``N = 1 … len(errors)`` (non-decreasing)."""
    return np.maximum.accumulate(np.asarray(errors, dtype=float))


@dataclass(frozen=True)
class MaxErrorCurve:
    """Quantiles of ``δ_N`` over random test sets of ``counts[i]`` ``unit``s (points or
    trajectories) drawn without replacement from one test set."""

    unit: str
    counts: np.ndarray
    median: np.ndarray
    low: np.ndarray
    high: np.ndarray
    level: float
    total: int


def max_error_curve(
    errors: np.ndarray,
    counts: Sequence[int],
    rng: np.random.Generator,
    groups: np.ndarray | None = None,
    n_orders: int = 200,
    level: float = 0.9,
) -> MaxErrorCurve:
    """``δ_N`` against ``N`` with a ``level`` band, from ``n_orders`` random orders of the
    test points or, with ``groups`` (each point's trajectory), of whole trajectories."""
    errors = np.asarray(errors, dtype=float)
    if groups is None:
        units, unit = errors, "points"
    else:
        labels, index = np.unique(np.asarray(groups), return_inverse=True)
        units = np.full(labels.size, -np.inf)
        np.maximum.at(units, index, errors)
        unit = "trajectories"
    counts = np.asarray(counts, dtype=int)
    if counts.min() < 1 or counts.max() > units.size:
        raise ValueError(f"counts: must lie in [1, {units.size}] ({unit}), got {counts}")
    curves = np.stack([nested_maxima(rng.permutation(units))[counts - 1] for _ in range(n_orders)])
    tail = (1.0 - level) / 2.0
    low, median, high = np.quantile(curves, [tail, 0.5, 1.0 - tail], axis=0)
    return MaxErrorCurve(unit, counts, median, low, high, level, int(units.size))


def exceedance(errors: np.ndarray, delta: float, epsilon: float) -> float:
    """The empirical ``F(δ, ε) = Pr(δ - g(x) > ε)`` over the test points."""
    return float(np.mean(delta - np.asarray(errors, dtype=float) > epsilon))


@dataclass(frozen=True)
class UltimateBoundTest:
    """`prop: ultimate bound probability` for one controller: ``conclusive`` where
    ``δ_N < δ⁺``; then ``ε_N = δ⁺ - δ_N``, ``F = F(δ̂, ε_N)`` and ``P = 1 - F^N``."""

    delta_n: float
    delta_plus: float
    n_points: int
    epsilon_n: float
    exceedance: float
    probability: float

    @property
    def conclusive(self) -> bool:
        return self.delta_n < self.delta_plus

    @property
    def ratio(self) -> float:
        """``δ_N / δ⁺`` (below 1: the sufficient condition may hold)."""
        return self.delta_n / self.delta_plus if self.delta_plus > 0 else float("inf")


def ultimate_bound_test(
    errors: np.ndarray, delta_plus: float, delta_hat: float | None = None
) -> UltimateBoundTest:
    """The proposition's figures from a test set's errors; ``δ̂`` is ``δ_N`` unless a better
    estimate (a searched maximum) is given. Where ``δ_N ≥ δ⁺`` the proposition says nothing:
    ``ε_N ≤ 0`` and ``P = 0``."""
    errors = np.asarray(errors, dtype=float)
    delta_n = float(errors.max())
    delta_hat = max(delta_n, delta_n if delta_hat is None else float(delta_hat))
    epsilon = delta_plus - delta_n
    if epsilon <= 0:
        return UltimateBoundTest(delta_n, delta_plus, errors.size, epsilon, 1.0, 0.0)
    f = exceedance(errors, delta_hat, epsilon)
    return UltimateBoundTest(delta_n, delta_plus, errors.size, epsilon, f, 1.0 - f**errors.size)
