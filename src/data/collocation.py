"""A structured collocation solver for the Pontryagin boundary value problem (`eq: BVP`).

The BVP ``ẋ = f(x, u*(x; λ))``, ``λ̇ = -H_x``, ``x(0) = x0``, ``λ(T) = 0`` is discretised by
three-stage Lobatto IIIA collocation (the fourth-order Hermite–Simpson scheme that scipy's
``solve_bvp`` also uses) and solved by Newton's method. The Newton system is block banded
with separated boundary conditions, so instead of a generic sparse LU it is solved in
``O(M n³)`` by a backward Riccati sweep ``Δλ_i = S_i Δx_i + s_i`` (``S_M = 0`` from
``λ(T) = 0``), one LU-factored ``2n × 2n`` system per interval (:class:`_Linearization`),
followed by a forward pass of the (stable) closed-loop recursion for ``Δx``.

The mesh is refined where the collocation residual of the cubic interpolant, measured at the
interior five-point Lobatto nodes of each interval, exceeds the tolerance, with as many new
nodes as an ``h³`` error model asks for. The cost-to-go ``V`` is the Simpson quadrature of
``L`` that the same collocation applies to ``V̇ = -L``.

This module is numpy, with torch's LAPACK (MKL) for the per-interval factorisations (faster
than scipy's OpenBLAS at these sizes and less disturbed by a busy second core; docs/data.md's
solver decisions). It knows the problem only through two callables (the Jacobian may come in the
block form :class:`HamiltonianBlocks`, which makes the Newton matrices cheaper to build).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from scipy.linalg.lapack import dgetrs as _getrs

from src.data.hamiltonian import HamiltonianBlocks, VectorField, VectorFieldJacobian
from src.data.mesh import (
    cost_to_go,
    midpoints,
    nodes_to_insert,
    quadrature_inserts,
    refine,
    residuals,
)

#: Error order in h of the residual of the cubic interpolant per interval, used to choose
#: how many nodes to insert: nominally O(h⁴), but 3 (more nodes at once) saves a round on
#: Burgers, where stiff modes reduce the order.
_RESIDUAL_ORDER = 3.0
#: Intervals linearised at a time.
_CHUNK = 16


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


class _Linearization:
    """The Newton matrices of one mesh, factored by a backward Riccati sweep.

    Interval ``i`` of the linearised collocation equations reads
    ``right_i Δy_{i+1} = left_i Δy_i - r_i``. With ``Δλ_{i+1} = S_{i+1} Δx_{i+1} + s_{i+1}``
    (``S_M = 0`` from ``λ(T) = 0``) it is a square system for ``(Δx_{i+1}, Δλ_i)``::

        [right_x + right_λ S_{i+1} | -left_λ] [Δx_{i+1}; Δλ_i] = left_x Δx_i - r_i - right_λ s_{i+1}

    whose LU factors give ``Δx_{i+1} = T_i Δx_i + q_i`` and ``Δλ_i = S_i Δx_i + s_i``. Only
    ``n``-column blocks are solved for and no transition matrix is inverted. The factors are
    kept between iterations so that chord (simplified Newton) steps cost one triangular solve
    per interval.
    """

    def __init__(self, t: np.ndarray, y: np.ndarray, fun: VectorField, jac: VectorFieldJacobian):
        n2 = y.shape[1]
        n = n2 // 2
        M = t.size - 1
        h = np.diff(t)
        f, _ = fun(y)
        ym, _, _ = midpoints(t, y, f, fun)
        self.n = n
        self.right_lam = np.empty((M, n2, n))
        # T_i and S_i are views into LAPACK's column-major solutions (no copies).
        self.S: list[np.ndarray] = [None] * M + [np.zeros((n, n))]  # type: ignore[list-item]
        self.T: list[np.ndarray] = [None] * M  # type: ignore[list-item]
        self.factors: list[tuple[np.ndarray, np.ndarray]] = [None] * M  # type: ignore[list-item]
        diag = np.arange(n2)
        # Chunks of intervals keep the (chunk, 2n, 2n) temporaries in cache.
        for end in range(M, 0, -_CHUNK):
            start = max(0, end - _CHUNK)
            J_any = jac(y[start : end + 1])
            Jm_any = jac(ym[start:end])
            hc = h[start:end, None, None]
            # left = -∂r_i/∂y_i and right = ∂r_i/∂y_{i+1} for the residual r_i of the class
            # doc: I + h/3 Jm + h/6 J_i + h²/12 Jm J_i, and I - h/3 Jm - h/6 J_{i+1} + h²/12
            # Jm J_{i+1}.
            a, b, c = hc / 3.0, hc / 6.0, hc * hc / 12.0
            if isinstance(J_any, HamiltonianBlocks):
                left = Jm_any.affine_product(J_any.points(slice(None, -1)), a, b, c)
                right = Jm_any.affine_product(J_any.points(slice(1, None)), -a, -b, c)
            else:
                J, Jm = J_any, Jm_any
                left = Jm @ J[:-1]
                left *= c
                left += b * J[:-1]
                left += a * Jm
                left[:, diag, diag] += 1.0
                right = Jm @ J[1:]
                right *= c
                right -= b * J[1:]
                right -= a * Jm
                right[:, diag, diag] += 1.0
            self.right_lam[start:end] = right[:, :, n:]
            right_t, left_t = torch.from_numpy(right), torch.from_numpy(left)
            for i in range(end - 1, start - 1, -1):
                k = i - start
                S_next = torch.from_numpy(self.S[i + 1])  # a view, no copy
                K = torch.cat(
                    [torch.addmm(right_t[k, :, :n], right_t[k, :, n:], S_next), -left_t[k, :, n:]],
                    dim=1,
                )
                lu, piv, info = torch.linalg.lu_factor_ex(K)
                if info.item() != 0:
                    raise np.linalg.LinAlgError(f"singular Riccati step at interval {i}")
                X = torch.linalg.lu_solve(lu, piv, left_t[k, :, :n])
                # LAPACK's layout: the column-major factors and 0-based pivots serve the
                # chord steps' one-vector solves through scipy's getrs without a copy.
                self.factors[i] = (lu.numpy(), piv.numpy() - 1)
                self.T[i], self.S[i] = X[:n].numpy(), X[n:].numpy()

    def step(self, r: np.ndarray, lam_T: np.ndarray, dx0: np.ndarray) -> np.ndarray:
        """Newton step for collocation residuals ``r``, terminal ``λ_M`` and ``Δx_0``."""
        n = self.n
        M = r.shape[0]
        s = np.empty((M + 1, n))
        q = np.empty((M, n))
        s[M] = -lam_T
        for i in range(M - 1, -1, -1):
            z, _ = _getrs(*self.factors[i], -r[i] - self.right_lam[i] @ s[i + 1])
            q[i], s[i] = z[:n], z[n:]
        dy = np.empty((M + 1, 2 * n))
        dx = dx0
        for i in range(M + 1):
            dy[i, :n] = dx
            dy[i, n:] = self.S[i] @ dx + s[i]
            if i < M:
                dx = self.T[i] @ dx + q[i]
        return dy


def initial_layer(
    t: np.ndarray, y: np.ndarray, first_step: float, growth: float = 1.5
) -> tuple[np.ndarray, np.ndarray]:
    """Replace the start of mesh ``t`` by steps ``first_step·growth^k`` until they reach its
    spacing; ``y`` is interpolated linearly onto the new nodes.

    Lobatto IIIA is A-stable but not L-stable: a mode with ``hμ → -∞`` has amplification
    ``R(hμ) → 1`` per interval, so stiff content of ``x0`` survives the whole horizon in the
    discrete solution. It is harmless at the nodes (~1e-9 on Burgers) but the cubic
    interpolant amplifies it by about ``hμ²`` in the residual, which then asks for a fine
    mesh everywhere. A geometric layer passes every stiff mode through steps with
    ``h|μ| ≈ 1``, where the scheme damps it.
    """
    spacing = np.diff(t)
    steps = first_step * growth ** np.arange(200)
    nodes = np.cumsum(steps)
    local = np.interp(nodes, t[:-1], spacing)
    inside = np.flatnonzero(steps >= local)
    nodes = nodes[: inside[0] if inside.size else nodes.size]
    nodes = nodes[nodes < t[-1]]
    if nodes.size == 0:
        return t, y
    end = nodes[-1] + 0.5 * np.interp(nodes[-1], t[:-1], spacing)
    keep = t > end
    new_t = np.concatenate([t[:1], nodes, t[keep]])
    layer = np.stack([np.interp(nodes, t, column) for column in y.T], axis=1)
    return new_t, np.vstack([y[:1], layer, y[keep]])


def _collocation_residual(t, y, fun):
    h = np.diff(t)[:, None]
    f, _ = fun(y)
    _, fm, _ = midpoints(t, y, f, fun)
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
    extend: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray] | None] | None = None,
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
    extend
        Called with ``(t, y)`` whenever Newton has converged on a mesh not yet refined; it
        may return a longer mesh and guess to solve instead, or ``None``. Horizon
        continuation through it runs on the coarse mesh, where Newton is cheapest.
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.array(y, dtype=np.float64)
    total_newton = 0
    halvings = 0

    def result(converged, message, residual, refinements, V=None):
        V = cost_to_go(t, y, fun) if V is None else V
        return CollocationResult(t, y, V, converged, message, total_newton, residual, refinements)

    refinement = 0
    while refinement <= max_refinements:
        guess = y
        y, ok, its = _newton(t, y, x0, fun, jac, max_newton, newton_tol)
        total_newton += its
        while not ok and 2 * t.size - 1 <= max_nodes and halvings < max_halvings:
            # Newton can stall on a coarse mesh (a kink of a saturated u*): halve every
            # interval and start again from the guess.
            halvings += 1
            t, y = refine(t, guess, fun, np.ones(t.size - 1, dtype=int))
            guess = y
            y, ok, its = _newton(t, y, x0, fun, jac, max_newton, newton_tol)
            total_newton += its
        if not ok:
            message = f"Newton did not converge on a mesh of {t.size} nodes"
            return result(False, message, np.inf, refinement, V=np.full(t.size, np.nan))
        longer = extend(t, y) if extend is not None and refinement == 0 else None
        if longer is not None:
            t, y = longer
            continue
        res = residuals(t, y, fun, residual_floor)
        inserts = nodes_to_insert(res / tol, _RESIDUAL_ORDER)
        if quadrature_tol is not None:
            inserts = np.maximum(inserts, quadrature_inserts(t, y, fun, quadrature_tol))
        if not inserts.any():
            return result(True, "converged", float(res.max()), refinement)
        t_new, y_new = refine(t, y, fun, inserts)
        if t_new.size > max_nodes:
            message = f"the mesh would exceed max_nodes={max_nodes}"
            return result(False, message, float(res.max()), refinement)
        t, y = t_new, y_new
        refinement += 1
    return result(False, "too many mesh refinements", float(res.max()), max_refinements)
