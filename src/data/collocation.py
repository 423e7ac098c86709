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


@dataclass(frozen=True)
class HamiltonianBlocks:
    """``∂[ẋ; λ̇]/∂[x; λ] = [[A, -F Fᵀ], [-diag(d), -Aᵀ]]`` at ``N`` points.

    The form of the Hamiltonian system's Jacobian for a constant input matrix, an unbounded
    control and a diagonal ``H_xx`` (Burgers): ``A = f_x`` ``(N, n, n)``, ``F`` ``(n, r)``
    with ``F Fᵀ = f_u R⁻¹ f_uᵀ / 2``, ``d = diag H_xx`` ``(N, n)``. Products of two such
    Jacobians then cost two ``n³`` products instead of one ``(2n)³``.
    """

    A: np.ndarray
    F: np.ndarray
    d: np.ndarray

    def dense(self) -> np.ndarray:
        """The ``(N, 2n, 2n)`` matrix."""
        N, n, _ = self.A.shape
        out = np.empty((N, 2 * n, 2 * n))
        out[:, :n, :n] = self.A
        out[:, :n, n:] = -(self.F @ self.F.T)
        out[:, n:, :n] = 0.0
        idx = np.arange(n)
        out[:, n + idx, idx] = -self.d
        out[:, n:, n:] = -self.A.transpose(0, 2, 1)
        return out

    def affine_product(
        self, other: HamiltonianBlocks, a: np.ndarray, b: np.ndarray, c: np.ndarray
    ) -> np.ndarray:
        """``I + a·self + b·other + c·(self @ other)`` pointwise, dense ``(N, 2n, 2n)``;
        ``a, b, c`` have shape ``(N, 1, 1)``. Built block by block, never forming either
        Jacobian densely."""
        Am, dm, F = self.A, self.d, self.F
        A, d = other.A, other.d
        N, n, _ = A.shape
        r = F.shape[1]
        idx = np.arange(n)
        out = np.empty((N, 2 * n, 2 * n))
        # self @ other = [[Am, -G], [-Dm, -Amᵀ]] [[A, -G], [-D, -Aᵀ]], G = F Fᵀ, D = diag(d):
        #   [[Am A + G D, G Aᵀ - Am G], [Amᵀ D - Dm A, Dm G + Amᵀ Aᵀ]].
        # Each block is one batched product whose rank-r terms ride along as r extra columns,
        # so every block is written in a pass or two.
        # top left: (c Am + b I) A + c F (Fᵀ D) + a Am + I
        lhs = np.empty((N, n, n + r))
        np.multiply(Am, c, out=lhs[:, :, :n])
        lhs[:, idx, idx] += b[:, :, 0]
        np.multiply(F, c, out=lhs[:, :, n:])
        rhs = np.empty((N, n + r, n))
        rhs[:, :n] = A
        np.multiply(F.T[None], d[:, None, :], out=rhs[:, n:])
        tl = np.matmul(lhs, rhs, out=out[:, :n, :n])
        tl += a * Am
        tl[:, idx, idx] += 1.0
        # top right: c (G Aᵀ - Am G) - (a + b) G = [F, -(c Am F + (a + b) F)] [c (A F)ᵀ; Fᵀ]
        u = np.empty((N, n, 2 * r))
        u[:, :, :r] = F
        np.multiply(Am @ F, -c, out=u[:, :, r:])
        u[:, :, r:] -= (a + b) * F
        v = np.empty((N, 2 * r, n))
        np.multiply((A @ F).transpose(0, 2, 1), c, out=v[:, :r])
        v[:, r:] = F.T
        np.matmul(u, v, out=out[:, :n, n:])
        # bottom left: c (Amᵀ D - Dm A) - a Dm - b D
        bl = out[:, n:, :n]
        np.multiply(Am.transpose(0, 2, 1), c * d[:, None, :], out=bl)
        bl -= (c * dm[:, :, None]) * A
        bl[:, idx, idx] -= a[:, :, 0] * dm + b[:, :, 0] * d
        # bottom right, transposed: (c A - a I) Am + c G Dm - b A, plus I
        lhs[:, :, :n] = A
        lhs[:, :, :n] *= c
        lhs[:, idx, idx] -= a[:, :, 0]
        lhs[:, :, n:] = F
        rhs[:, :n] = Am
        np.multiply(F.T[None], (c[:, :, 0] * dm)[:, None, :], out=rhs[:, n:])
        br_t = np.matmul(lhs, rhs)
        br_t -= b * A
        out[:, n:, n:] = br_t.transpose(0, 2, 1)
        out[:, n + idx, n + idx] += 1.0
        return out

    def points(self, index: slice) -> HamiltonianBlocks:
        """The Jacobians at ``index`` of the points."""
        return HamiltonianBlocks(self.A[index], self.F, self.d[index])


#: f(y) -> (ẏ, L) for y of shape (N, 2n): the Hamiltonian vector field and the running cost.
VectorField = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
#: J(y) -> ∂ẏ/∂y: dense, shape (N, 2n, 2n), or structured (:class:`HamiltonianBlocks`).
VectorFieldJacobian = Callable[[np.ndarray], "np.ndarray | HamiltonianBlocks"]

_LOBATTO5 = 0.5 * np.sqrt(3.0 / 7.0)
#: Error orders in h of the residual of the cubic interpolant and of the trapezoidal rule
#: per interval, used to choose how many nodes to insert. The residual is nominally O(h⁴),
#: but 3 (more nodes at once) saves a round on Burgers, where stiff modes reduce the order.
_RESIDUAL_ORDER = 3.0
_TRAPEZOID_ORDER = 3.0
_MAX_INSERTS = 4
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


def _midpoints(t, y, f, fun):
    h = np.diff(t)[:, None]
    ym = 0.5 * (y[:-1] + y[1:]) - 0.125 * h * (f[1:] - f[:-1])
    fm, Lm = fun(ym)
    return ym, fm, Lm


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
        ym, _, _ = _midpoints(t, y, f, fun)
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


def _refine(t, y, fun, inserts):
    """Insert ``inserts[i]`` equally spaced nodes into interval ``i`` (Hermite-interpolated)."""
    f, _ = fun(y)
    h = np.diff(t)
    pieces_t, pieces_y = [t[:1]], [y[:1]]
    for i in range(t.size - 1):
        for tau in np.arange(1, inserts[i] + 1) / (inserts[i] + 1):
            pieces_t.append(np.array([t[i] + tau * h[i]]))
            pieces_y.append(_hermite(y[i], f[i], y[i + 1], f[i + 1], h[i], tau)[0][None])
        pieces_t.append(t[i + 1 : i + 2])
        pieces_y.append(y[i + 1 : i + 2])
    return np.concatenate(pieces_t), np.concatenate(pieces_y)


def _inserts(ratio: np.ndarray, order: float) -> np.ndarray:
    """Nodes to insert per interval so that an error ``∝ h^order`` at ``ratio × target``
    falls to half the target (at least one where ``ratio > 1``, at most four)."""
    need = np.ceil((2.0 * np.maximum(ratio, 0.0)) ** (1.0 / order)) - 1.0
    return np.where(ratio > 1.0, np.clip(need, 1, _MAX_INSERTS), 0).astype(int)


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
            t, y = _refine(t, guess, fun, np.ones(t.size - 1, dtype=int))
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
        res = _residuals(t, y, fun, residual_floor)
        inserts = _inserts(res / tol, _RESIDUAL_ORDER)
        if quadrature_tol is not None:
            # The samples must also resolve L for the trapezoidal rule (the data's V check):
            # refine where the trapezoid and the collocation's Simpson rule disagree.
            simpson, trapezoid = _interval_integrals(t, y, fun)
            gap = np.abs(trapezoid - simpson)
            budget = 0.5 * quadrature_tol * simpson.sum()
            if gap.sum() > budget:
                quadrature = _inserts(gap / (budget / gap.size), _TRAPEZOID_ORDER)
                inserts = np.maximum(inserts, quadrature)
        if not inserts.any():
            return result(True, "converged", float(res.max()), refinement)
        t_new, y_new = _refine(t, y, fun, inserts)
        if t_new.size > max_nodes:
            message = f"the mesh would exceed max_nodes={max_nodes}"
            return result(False, message, float(res.max()), refinement)
        t, y = t_new, y_new
        refinement += 1
    return result(False, "too many mesh refinements", float(res.max()), max_refinements)
