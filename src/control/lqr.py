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
    """Solve the continuous algebraic Riccati equation for ``problem``'s linearisation."""
    A, B, Q, R = problem.linearize()
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(
            f"no stabilising Riccati solution for {problem.name}: is (A, B) stabilisable "
            f"and (A, Q^1/2) detectable? ({exc})"
        ) from exc
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(R, B.T @ P)
    return LQR(A=A, B=B, Q=Q, R=R, P=P, K=K, x_f=problem.x_f.copy(), u_f=problem.u_f.copy())
