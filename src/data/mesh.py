"""The collocation mesh of :mod:`src.data.collocation`: the cubic (Hermite) interpolant of the
Lobatto IIIA collocation and its residual at the interior five-point Lobatto nodes, how many
nodes each interval needs (an ``h³`` error model), the refined mesh, and the Simpson and
trapezoidal quadratures of ``L`` (the cost-to-go ``V``)."""

from __future__ import annotations

import numpy as np

from src.data.hamiltonian import VectorField

_LOBATTO5 = 0.5 * np.sqrt(3.0 / 7.0)
#: Error order in h of the trapezoidal rule per interval (how many nodes to insert).
_TRAPEZOID_ORDER = 3.0
_MAX_INSERTS = 4


def midpoints(
    t: np.ndarray, y: np.ndarray, f: np.ndarray, fun: VectorField
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The interpolant's midpoint of every interval, and the vector field and ``L`` there."""
    h = np.diff(t)[:, None]
    ym = 0.5 * (y[:-1] + y[1:]) - 0.125 * h * (f[1:] - f[:-1])
    fm, Lm = fun(ym)
    return ym, fm, Lm


def hermite(y0, f0, y1, f1, h, tau):
    """The cubic Hermite interpolant through ``(y, f)`` at both ends, and its derivative, at
    ``t_i + τ h``."""
    s = (
        (2 * tau**3 - 3 * tau**2 + 1) * y0
        + (tau**3 - 2 * tau**2 + tau) * h * f0
        + (-2 * tau**3 + 3 * tau**2) * y1
        + (tau**3 - tau**2) * h * f1
    )
    ds = (
        (6 * tau**2 - 6 * tau) / h * (y0 - y1)
        + (3 * tau**2 - 4 * tau + 1) * f0
        + (3 * tau**2 - 2 * tau) * f1
    )
    return s, ds


def residuals(t, y, fun, residual_floor):
    """RMS collocation residual per interval, relative to ``floor + |f|`` (as solve_bvp).

    Measured at the two interior nodes of the five-point Lobatto rule (the interpolant
    satisfies the ODE at the ends and the midpoint by construction).
    """
    h = np.diff(t)[:, None]
    f, _ = fun(y)
    res = np.zeros(t.size - 1)
    for tau in (0.5 - _LOBATTO5, 0.5 + _LOBATTO5):
        s, ds = hermite(y[:-1], f[:-1], y[1:], f[1:], h, tau)
        fs, _ = fun(s)
        rel = (ds - fs) / (residual_floor + np.abs(fs))
        res += 0.5 * (49.0 / 90.0) * np.sum(rel * rel, axis=1)
    return np.sqrt(res)


def refine(t, y, fun, inserts):
    """Insert ``inserts[i]`` equally spaced nodes into interval ``i`` (Hermite-interpolated)."""
    f, _ = fun(y)
    h = np.diff(t)
    pieces_t, pieces_y = [t[:1]], [y[:1]]
    for i in range(t.size - 1):
        for tau in np.arange(1, inserts[i] + 1) / (inserts[i] + 1):
            pieces_t.append(np.array([t[i] + tau * h[i]]))
            pieces_y.append(hermite(y[i], f[i], y[i + 1], f[i + 1], h[i], tau)[0][None])
        pieces_t.append(t[i + 1 : i + 2])
        pieces_y.append(y[i + 1 : i + 2])
    return np.concatenate(pieces_t), np.concatenate(pieces_y)


def nodes_to_insert(ratio: np.ndarray, order: float) -> np.ndarray:
    """Nodes to insert per interval so that an error ``∝ h^order`` at ``ratio × target``
    falls to half the target (at least one where ``ratio > 1``, at most four)."""
    need = np.ceil((2.0 * np.maximum(ratio, 0.0)) ** (1.0 / order)) - 1.0
    return np.where(ratio > 1.0, np.clip(need, 1, _MAX_INSERTS), 0).astype(int)


def interval_integrals(t, y, fun):
    """Per-interval ``∫L dt`` by the collocation's Simpson rule and by the trapezoidal rule."""
    f, L = fun(y)
    _, _, Lm = midpoints(t, y, f, fun)
    h = np.diff(t)
    return h / 6.0 * (L[:-1] + 4.0 * Lm + L[1:]), h / 2.0 * (L[:-1] + L[1:])


def quadrature_inserts(t, y, fun, quadrature_tol: float) -> np.ndarray:
    """Nodes to insert per interval so that the samples also resolve ``L`` for the
    trapezoidal rule (the data's ``V`` check): where the trapezoid and the collocation's
    Simpson rule disagree by more than the interval's share of ``quadrature_tol / 2``."""
    simpson, trapezoid = interval_integrals(t, y, fun)
    gap = np.abs(trapezoid - simpson)
    budget = 0.5 * quadrature_tol * simpson.sum()
    if gap.sum() <= budget:
        return np.zeros(gap.size, dtype=int)
    return nodes_to_insert(gap / (budget / gap.size), _TRAPEZOID_ORDER)


def cost_to_go(t: np.ndarray, y: np.ndarray, fun: VectorField) -> np.ndarray:
    """``V(t_i) = ∫_{t_i}^T L dt`` by the Simpson rule of the collocation (``V(T) = 0``)."""
    simpson, _ = interval_integrals(t, y, fun)
    return np.concatenate([np.cumsum(simpson[::-1])[::-1], [0.0]])
