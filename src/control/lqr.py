"""The linear quadratic regulator (`eq: CARE`, `eq: LQR value`, `eq: LQR control`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from src.problems.base import OptimalControlProblem, as_batch


@dataclass(frozen=True)
class LQR:
    """LQR of a problem linearised at ``(x_f, u_f)``.

    Attributes
    ----------
    P
        Stabilising solution of ``Q + A^T P + P A - P B R⁻¹ B^T P = 0`` (`eq: CARE`).
    K
        Gain ``R⁻¹ B^T P`` (`eq: LQR control`).
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    K: np.ndarray
    x_f: np.ndarray
    u_f: np.ndarray

    def value(self, x: np.ndarray) -> np.ndarray:
        """``V^LQR(x) = e^T P e`` (`eq: LQR value`), shape ``(N,)``."""
        e = as_batch(x, self.x_f.size, "x") - self.x_f
        return np.einsum("ni,ij,nj->n", e, self.P, e)

    def costate(self, x: np.ndarray) -> np.ndarray:
        """``∇V^LQR(x) = 2 P e``, shape ``(N, n)``."""
        e = as_batch(x, self.x_f.size, "x") - self.x_f
        return 2.0 * e @ self.P.T

    def control(self, x: np.ndarray) -> np.ndarray:
        """``u^LQR(x) = u_f - K e``, shape ``(N, m)`` (unsaturated)."""
        e = as_batch(x, self.x_f.size, "x") - self.x_f
        return self.u_f - e @ self.K.T

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        """``A - B K``."""
        return self.A - self.B @ self.K

    def riccati_residual(self) -> np.ndarray:
        """Left-hand side of `eq: CARE` at ``P`` (zero up to round-off)."""
        A, B, Q, R, P = self.A, self.B, self.Q, self.R, self.P
        return Q + A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P)


def solve_lqr(problem: OptimalControlProblem) -> LQR:
    """Solve the continuous algebraic Riccati equation for ``problem``'s linearisation.

    Where the problem names :meth:`~src.problems.base.OptimalControlProblem.lqr_coordinates`
    ``T``, the equation is solved for ``(TᵀAT, TᵀB, TᵀQT, R)`` and ``P = T P_r Tᵀ``,
    ``K = K_r Tᵀ``: the left-out coordinates must neither drive the others nor be weighted
    (``TᵀA(I - TTᵀ) = 0``, ``Q(I - TTᵀ) = 0``), so that ``P`` solves the full equation too
    and ``A - BK`` keeps their modes as they are."""
    A, B, Q, R = problem.linearize()
    T = problem.lqr_coordinates()
    if T is None:
        T = np.eye(A.shape[0])
    left_out = np.eye(A.shape[0]) - T @ T.T
    if not (np.allclose(T.T @ A @ left_out, 0.0) and np.allclose(Q @ left_out, 0.0)):
        raise ValueError(
            f"{problem.name}: the coordinates its LQR leaves out drive the others or are "
            "weighted by the cost at x_f"
        )
    try:
        P_r = scipy.linalg.solve_continuous_are(T.T @ A @ T, T.T @ B, T.T @ Q @ T, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(
            f"no stabilising Riccati solution for {problem.name}: is (A, B) stabilisable "
            f"and (A, Q^1/2) detectable? ({exc})"
        ) from exc
    A_r, B_r = T.T @ A @ T, T.T @ B
    closed = np.linalg.eigvals(A_r - B_r @ np.linalg.solve(R, B_r.T @ P_r)).real.max()
    if not closed < 0.0:  # scipy returns a huge P rather than fail on some unstabilisable pairs
        raise ValueError(
            f"no stabilising Riccati solution for {problem.name}: A - BK has an eigenvalue "
            f"with real part {closed:.3g} (is (A, B) stabilisable?)"
        )
    P = T @ (0.5 * (P_r + P_r.T)) @ T.T
    K = np.linalg.solve(R, B.T @ P)
    return LQR(A=A, B=B, Q=Q, R=R, P=P, K=K, x_f=problem.x_f.copy(), u_f=problem.u_f.copy())
