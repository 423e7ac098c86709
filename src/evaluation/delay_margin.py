"""The linear delay margin at the closed-loop equilibrium (the robustness margins' linear
reference, :mod:`src.evaluation.robustness`): the loop linearised there, in the problem's chart
where it has one, and the smallest delay at which its linearisation loses stability."""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize

from src.problems.base import OptimalControlProblem
from src.simulation.closed_loop import FeedbackController


def closed_loop_linearisation(
    problem: OptimalControlProblem, controller: FeedbackController, x_bar: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, K)`` of the loop ``ẋ = f(x, û(x))`` linearised at ``x_bar``: ``f_x``, ``f_u``
    and ``û_x``; on a problem's chart (:meth:`~src.problems.base.OptimalControlProblem.
    chart_coordinates` ``C``, :meth:`~src.problems.base.OptimalControlProblem.lift`), those of
    ``ż = Cᵀf(x(z), û(x(z)))``, ``CᵀA ∂x/∂z``, ``CᵀB`` and ``K ∂x/∂z``, as local stability
    judges it (a conserved quantity's zero eigenvalue left out)."""
    x = np.asarray(x_bar, dtype=np.float64)[None]
    u = controller.control(x)
    A, B, K = problem.jac_x(x, u)[0], problem.jac_u(x, u)[0], controller.control_jacobian(x)[0]
    chart = problem.chart_coordinates()
    if chart is None:
        return A, B, K
    dx_dz = problem.lift(chart.T @ x[0])[1]
    return chart.T @ A @ dx_dz, chart.T @ B, K @ dx_dz


def linear_delay_margin(A: np.ndarray, B: np.ndarray, K: np.ndarray, points: int = 4000) -> float:
    """The smallest delay ``τ`` at which ``ẋ = A x + B K x(t - τ)`` loses stability.

    The characteristic equation ``det(sI - A - BK e^{-sτ}) = 0`` has a root ``s = jω`` iff an
    eigenvalue ``g`` of ``G(jω) = K (jωI - A)⁻¹ B`` equals ``e^{jωτ}``: at each frequency
    where ``|g| = 1`` (located by Brent's method between grid points), ``τ = arg g / ω`` with
    the argument in ``[0, 2π)``. ``0`` if ``A + BK`` is not Hurwitz, ``∞`` if no eigenvalue
    reaches the unit circle.
    """
    A, B, K = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (A, B, K))
    if np.max(np.linalg.eigvals(A + B @ K).real) >= 0:
        return 0.0
    n = A.shape[0]
    scale = max(1.0, float(np.max(np.abs(np.linalg.eigvals(A)))), float(np.linalg.norm(B @ K)))
    omega = np.geomspace(1e-4, 1e2 * scale, points)

    def eigenvalues(w: np.ndarray) -> np.ndarray:
        out = []
        for chunk in np.array_split(np.atleast_1d(w), max(1, w.size // 256)):
            M = 1j * chunk[:, None, None] * np.eye(n) - A
            G = K @ np.linalg.solve(M, np.broadcast_to(B, (chunk.size, *B.shape)))
            g = np.linalg.eigvals(G)
            out.append(np.take_along_axis(g, np.argsort(-np.abs(g), axis=1), axis=1))
        return np.concatenate(out)

    g = eigenvalues(omega)
    margin = math.inf
    for k in range(g.shape[1]):
        excess = np.abs(g[:, k]) - 1.0
        for i in np.flatnonzero(np.sign(excess[:-1]) != np.sign(excess[1:])):
            w = scipy.optimize.brentq(
                lambda v, k=k: abs(eigenvalues(np.array([v]))[0, k]) - 1.0,
                omega[i],
                omega[i + 1],
                xtol=1e-14,
                rtol=1e-12,
            )
            phase = float(np.angle(eigenvalues(np.array([w]))[0, k])) % (2 * np.pi)
            margin = min(margin, phase / w)
    return margin
