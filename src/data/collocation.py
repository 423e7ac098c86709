"""A structured collocation solver for the Pontryagin boundary value problem (`eq: BVP`).

The BVP ``ẋ = f(x, u*(x; λ))``, ``λ̇ = -H_x``, ``x(0) = x0``, ``λ(T) = 0`` is discretised by
three-stage Lobatto IIIA collocation (the fourth-order Hermite–Simpson scheme that scipy's
``solve_bvp`` also uses) and solved by Newton's method. The Newton system is block banded
with separated boundary conditions, so instead of a generic sparse LU it is solved in
``O(M n³)`` by

1. forming every interval's linearised transition ``Δy_{i+1} = Φ_i Δy_i + φ_i`` in one
   batched dense solve over all intervals, and
2. a backward Riccati sweep ``Δλ_i = S_i Δx_i + s_i`` (``S_M = 0`` from ``λ(T) = 0``)
   followed by a forward pass of the (stable) closed-loop recursion for ``Δx``.

The mesh is refined where the collocation residual of the cubic interpolant, measured at the
interior five-point Lobatto nodes of each interval, exceeds the tolerance. The cost-to-go
``V`` is the Simpson quadrature of ``L`` that the same collocation applies to ``V̇ = -L``.

This module is plain numpy; it knows the problem only through two callables.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: f(y) -> (ẏ, L) for y of shape (N, 2n): the Hamiltonian vector field and the running cost.
VectorField = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
#: J(y) -> ∂ẏ/∂y of shape (N, 2n, 2n).
VectorFieldJacobian = Callable[[np.ndarray], np.ndarray]

_LOBATTO5 = 0.5 * np.sqrt(3.0 / 7.0)


@dataclass
class CollocationResult:
    """Output of :func:`solve_collocation`."""

    t: np.ndarray
    y: np.ndarray
    V: np.ndarray
    converged: bool
    message: str
    newton_iterations: int
    max_residual: float
    refinements: int


def _midpoints(t, y, f, fun):
    h = np.diff(t)[:, None]
    ym = 0.5 * (y[:-1] + y[1:]) - 0.125 * h * (f[1:] - f[:-1])
    fm, Lm = fun(ym)
    return ym, fm, Lm


class _Linearization:
    """Newton matrices of one mesh: transitions ``Φ_i``, ``(right_i)⁻¹`` and the Riccati sweep.

    Kept between iterations so that chord (simplified Newton) steps cost only matrix-vector
    products.
    """

    def __init__(self, t: np.ndarray, y: np.ndarray, fun: VectorField, jac: VectorFieldJacobian):
        n2 = y.shape[1]
        n = n2 // 2
        h = np.diff(t)
        eye = np.eye(n2)
        f, _ = fun(y)
        ym, _, _ = _midpoints(t, y, f, fun)
        J = jac(y)
        Jm = (2.0 * h / 3.0)[:, None, None] * jac(ym)
        h8 = (h / 8.0)[:, None, None]
        h6 = (h / 6.0)[:, None, None]
        left = eye + h6 * J[:-1] + Jm @ (0.5 * eye + h8 * J[:-1])
        right = eye - h6 * J[1:] - Jm @ (0.5 * eye - h8 * J[1:])
        self.right_inv = np.linalg.inv(right)
        Phi = self.right_inv @ left
        self.Pxx, self.Pxl = Phi[:, :n, :n], Phi[:, :n, n:]
        self.Plx, self.Pll = Phi[:, n:, :n], Phi[:, n:, n:]
        M = t.size - 1
        # Backward Riccati sweep Δλ_i = S_i Δx_i + s_i with S_M = 0 (λ(T) = 0 is linear).
        self.S = np.zeros((M + 1, n, n))
        self.W_inv = np.empty((M, n, n))
        for i in range(M - 1, -1, -1):
            self.W_inv[i] = np.linalg.inv(self.Pll[i] - self.S[i + 1] @ self.Pxl[i])
            self.S[i] = self.W_inv[i] @ (self.S[i + 1] @ self.Pxx[i] - self.Plx[i])

    def step(self, r: np.ndarray, lam_T: np.ndarray, dx0: np.ndarray) -> np.ndarray:
        """Newton step for collocation residuals ``r``, terminal ``λ_M`` and ``Δx_0``."""
        n = dx0.size
        phi = np.einsum("mij,mj->mi", self.right_inv, -r)
        phx, phl = phi[:, :n], phi[:, n:]
        M = r.shape[0]
        s = np.empty((M + 1, n))
        s[M] = -lam_T
        for i in range(M - 1, -1, -1):
            s[i] = self.W_inv[i] @ (self.S[i + 1] @ phx[i] + s[i + 1] - phl[i])
        dy = np.empty((M + 1, 2 * n))
        dx = dx0
        for i in range(M + 1):
            dl = self.S[i] @ dx + s[i]
            dy[i, :n], dy[i, n:] = dx, dl
            if i < M:
                dx = self.Pxx[i] @ dx + self.Pxl[i] @ dl + phx[i]
        return dy


def _collocation_residual(t, y, fun):
    h = np.diff(t)[:, None]
    f, _ = fun(y)
    _, fm, _ = _midpoints(t, y, f, fun)
    return y[1:] - y[:-1] - h / 6.0 * (f[:-1] + 4.0 * fm + f[1:])


def _newton(
    t: np.ndarray,
    y: np.ndarray,
    x0: np.ndarray,
    fun: VectorField,
    jac: VectorFieldJacobian,
    max_iter: int,
    step_tol: float,
) -> tuple[np.ndarray, bool, int]:
    """Newton iterations on the Lobatto IIIA collocation equations for a fixed mesh.

    After a full Newton step the next steps reuse its matrices (chord steps) for as long as
    they contract the step by at least 4×; then the matrices are rebuilt.
    """
    n = x0.size
    scale = max(np.abs(y).max(), 1e-300)
    lin = None
    previous = np.inf
    for it in range(1, max_iter + 1):
        fresh = lin is None
        if fresh:
            try:
                lin = _Linearization(t, y, fun, jac)
            except np.linalg.LinAlgError:
                return y, False, it
        r = _collocation_residual(t, y, fun)
        dy = lin.step(r, y[-1, n:], x0 - y[0, :n])
        if not np.all(np.isfinite(dy)):
            return y, False, it
        size = np.abs(dy).max()
        if not fresh and size > 0.25 * previous:
            lin = None  # the chord step is not contracting: rebuild and retry from here
            previous = np.inf
            continue
        if fresh:
            # Damped full step: halve it until the residual decreases (far from the solution
            # the full Newton step can overshoot, e.g. across a control saturation).
            r_norm = np.abs(r).max()
            alpha = 1.0
            for _ in range(8):
                trial = y + alpha * dy
                if np.abs(_collocation_residual(t, trial, fun)).max() < r_norm or alpha < 0.01:
                    break
                alpha *= 0.5
            y = trial
            if alpha < 1.0:
                lin, previous = None, np.inf  # rebuild at the damped iterate
                continue
        else:
            y = y + dy
        previous = size
        if size <= step_tol * scale:
            return y, True, it
    return y, False, max_iter


def _hermite(y0, f0, y1, f1, h, tau):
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


def _residuals(t, y, fun, residual_floor):
    """RMS collocation residual per interval, relative to ``floor + |f|`` (as solve_bvp).

    Measured at the two interior nodes of the five-point Lobatto rule (the interpolant
    satisfies the ODE at the ends and the midpoint by construction).
    """
    h = np.diff(t)[:, None]
    f, _ = fun(y)
    res = np.zeros(t.size - 1)
    for tau in (0.5 - _LOBATTO5, 0.5 + _LOBATTO5):
        s, ds = _hermite(y[:-1], f[:-1], y[1:], f[1:], h, tau)
        fs, _ = fun(s)
        rel = (ds - fs) / (residual_floor + np.abs(fs))
        res += 0.5 * (49.0 / 90.0) * np.sum(rel * rel, axis=1)
    return np.sqrt(res)


def _refine(t, y, fun, res, tol):
    """Insert one node (two where the residual is ≥ 100·tol) in each failing interval."""
    f, _ = fun(y)
    h = np.diff(t)
    pieces_t, pieces_y = [t[:1]], [y[:1]]
    for i in range(t.size - 1):
        k = 0 if res[i] <= tol else (1 if res[i] < 100 * tol else 2)
        for tau in np.arange(1, k + 1) / (k + 1):
            pieces_t.append(np.array([t[i] + tau * h[i]]))
            pieces_y.append(_hermite(y[i], f[i], y[i + 1], f[i + 1], h[i], tau)[0][None])
        pieces_t.append(t[i + 1 : i + 2])
        pieces_y.append(y[i + 1 : i + 2])
    return np.concatenate(pieces_t), np.concatenate(pieces_y)


def _interval_integrals(t, y, fun):
    """Per-interval ``∫L dt`` by the collocation's Simpson rule and by the trapezoidal rule."""
    f, L = fun(y)
    _, _, Lm = _midpoints(t, y, f, fun)
    h = np.diff(t)
    return h / 6.0 * (L[:-1] + 4.0 * Lm + L[1:]), h / 2.0 * (L[:-1] + L[1:])


def cost_to_go(t: np.ndarray, y: np.ndarray, fun: VectorField) -> np.ndarray:
    """``V(t_i) = ∫_{t_i}^T L dt`` by the Simpson rule of the collocation (``V(T) = 0``)."""
    simpson, _ = _interval_integrals(t, y, fun)
    return np.concatenate([np.cumsum(simpson[::-1])[::-1], [0.0]])


def solve_collocation(
    fun: VectorField,
    jac: VectorFieldJacobian,
    t: np.ndarray,
    y: np.ndarray,
    x0: np.ndarray,
    tol: float = 1e-4,
    max_nodes: int = 1500,
    residual_floor: float = 1.0,
    max_newton: int = 40,
    newton_tol: float = 1e-10,
    max_refinements: int = 12,
    max_halvings: int = 3,
    quadrature_tol: float | None = None,
) -> CollocationResult:
    """Solve ``ẏ = F(y)``, ``x(0) = x0``, ``λ(T) = 0`` for ``y = [x; λ]`` on mesh ``t``.

    Parameters
    ----------
    fun, jac
        The Hamiltonian vector field with running cost, and its Jacobian (batched).
    t, y
        Initial mesh ``(M+1,)`` and guess ``(M+1, 2n)``.
    tol
        Largest accepted RMS relative collocation residual per interval.
    residual_floor
        The residual is divided by ``residual_floor + |F|``; ``1`` is solve_bvp's choice.
    quadrature_tol
        If given, also refine until the trapezoidal rule on the nodes integrates ``L`` to
        about this relative accuracy (the nodes are the data's samples).
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.array(y, dtype=np.float64)
    total_newton = 0
    halvings = 0

    def result(converged, message, residual, refinements, V=None):
        V = cost_to_go(t, y, fun) if V is None else V
        return CollocationResult(t, y, V, converged, message, total_newton, residual, refinements)

    for refinement in range(max_refinements + 1):
        guess = y
        y, ok, its = _newton(t, y, x0, fun, jac, max_newton, newton_tol)
        total_newton += its
        while not ok and 2 * t.size - 1 <= max_nodes and halvings < max_halvings:
            # Newton can stall on a coarse mesh (a kink of a saturated u*): halve every
            # interval and start again from the guess.
            halvings += 1
            t, y = _refine(t, guess, fun, np.full(t.size - 1, 2 * tol), tol)
            guess = y
            y, ok, its = _newton(t, y, x0, fun, jac, max_newton, newton_tol)
            total_newton += its
        if not ok:
            message = f"Newton did not converge on a mesh of {t.size} nodes"
            return result(False, message, np.inf, refinement, V=np.full(t.size, np.nan))
        res = _residuals(t, y, fun, residual_floor)
        fail = res > tol
        if quadrature_tol is not None and not fail.any():
            # Samples must also resolve L for the trapezoidal rule (the data's V check):
            # refine where the trapezoid and the collocation's Simpson rule disagree.
            simpson, trapezoid = _interval_integrals(t, y, fun)
            gap = np.abs(trapezoid - simpson)
            V0 = simpson.sum()
            if gap.sum() > 0.5 * quadrature_tol * V0:
                fail = gap > 0.5 * quadrature_tol * V0 / gap.size
                res = np.where(fail, 2.0 * tol, res)
        if not fail.any():
            return result(True, "converged", float(res.max()), refinement)
        t_new, y_new = _refine(t, y, fun, res, tol)
        if t_new.size > max_nodes:
            message = f"the mesh would exceed max_nodes={max_nodes}"
            return result(False, message, float(res.max()), refinement)
        t, y = t_new, y_new
    return result(False, "too many mesh refinements", float(res.max()), max_refinements)
