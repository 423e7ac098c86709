"""Chebyshev–Gauss–Lobatto spectral operators (Trefethen, *Spectral Methods in MATLAB*)."""

from __future__ import annotations

import numpy as np


def chebyshev_nodes(n_intervals: int) -> np.ndarray:
    """The ``n_intervals + 1`` nodes ``ξ_j = cos(jπ/N)``, ``j = 0..N``, from 1 down to -1."""
    return np.cos(np.pi * np.arange(n_intervals + 1) / n_intervals)


def chebyshev_differentiation_matrix(n_intervals: int) -> np.ndarray:
    """The ``(N+1) × (N+1)`` Chebyshev differentiation matrix on :func:`chebyshev_nodes`."""
    N = n_intervals
    xi = chebyshev_nodes(N)
    c = np.ones(N + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** np.arange(N + 1)
    dxi = xi[:, None] - xi[None, :]
    D = np.outer(c, 1.0 / c) / (dxi + np.eye(N + 1))
    # Negative-sum trick: rows of a differentiation matrix annihilate constants.
    return D - np.diag(D.sum(axis=1))


def clenshaw_curtis_weights(n_intervals: int) -> np.ndarray:
    """Clenshaw–Curtis quadrature weights on :func:`chebyshev_nodes` (they sum to 2)."""
    N = n_intervals
    theta = np.pi * np.arange(N + 1) / N
    w = np.zeros(N + 1)
    inner = theta[1:-1]
    v = np.ones(N - 1)
    if N % 2 == 0:
        w[0] = w[-1] = 1.0 / (N**2 - 1)
        for k in range(1, N // 2):
            v -= 2.0 * np.cos(2 * k * inner) / (4 * k**2 - 1)
        v -= np.cos(N * inner) / (N**2 - 1)
    else:
        w[0] = w[-1] = 1.0 / N**2
        for k in range(1, (N - 1) // 2 + 1):
            v -= 2.0 * np.cos(2 * k * inner) / (4 * k**2 - 1)
    w[1:-1] = 2.0 * v / N
    return w
