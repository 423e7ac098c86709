"""The error threshold ``δ⁺`` of `lemma: ultimate boundedness` (`eq: ultimate bound error
condition`), with LQR's value as the Lyapunov function.

The lemma's Lyapunov function is ``W(x) = V^LQR(x) = eᵀPe``, ``e = x - x_f`` (the paper's
footnote), in the problem's norm ``‖e‖`` (:meth:`OptimalControlProblem.norm`; an
inner-product norm ``‖e‖² = eᵀGe``, Euclidean for Van der Pol, the quadrature norm for
Burgers). The constants of `eq: converse lyapunov properties` are then

- ``k1 = λ_min(P, G)``, ``k2 = λ_max(P, G)`` (generalised eigenvalues: ``k1‖e‖² ≤ W ≤ k2‖e‖²``);
- ``k4 = 2 k2`` (``∂W/∂x = 2Pe``, measured in the dual of the problem's norm);
- ``k3``, the largest constant with ``-∂W/∂x · f(x, u*(x)) ≥ k3‖e‖²`` on the ball, is not known
  in closed form for a nonlinear problem. Each optimal sample ``(x, u*(x))`` inside the ball
  gives an upper bound, its *decrease rate* ``-2eᵀP f(x, u*) / ‖e‖²``; ``k3`` is estimated by
  their minimum, so the estimated ``δ⁺`` is an upper estimate of the lemma's. A ``k3 ≤ 0``
  means ``W`` is not a Lyapunov function of the optimal closed loop on that ball: the lemma,
  with this ``W``, guarantees nothing there (``δ⁺ = 0``);
- ``L_u``, the Lipschitz constant of ``f`` in ``u`` (``‖B‖`` from the control's Euclidean norm
  to the problem's norm for a constant input matrix; its largest value over the samples
  otherwise).

For a linear plant ``f = Ax + Bu`` under its LQR control every rate is a Rayleigh quotient of
``Q + KᵀRK`` (the closed-loop Lyapunov equation ``(A - BK)ᵀP + P(A - BK) = -(Q + KᵀRK)``),
so ``k3 = λ_min(Q + KᵀRK, G)`` exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from src.control import LQR
from src.problems.base import OptimalControlProblem, as_batch


def norm_gram(problem: OptimalControlProblem) -> np.ndarray:
    """The Gram matrix ``G`` of the problem's norm, ``‖e‖² = eᵀGe``, by polarisation; a
    norm that is not an inner-product norm is a ``ValueError``."""
    n = problem.n_states
    unit = np.eye(n)
    squared = problem.norm(problem.x_f + (unit[:, None, :] + unit[None, :, :]).reshape(-1, n)) ** 2
    diagonal = np.diag(squared.reshape(n, n)) / 4.0
    gram = 0.5 * (squared.reshape(n, n) - diagonal[:, None] - diagonal[None, :])
    e = np.random.default_rng(0).standard_normal((8, n))
    expected = problem.norm(problem.x_f + e) ** 2
    if not np.allclose(np.einsum("ni,ij,nj->n", e, gram, e), expected, rtol=1e-10, atol=0.0):
        raise ValueError(f"{problem.name}: its norm is not an inner-product norm")
    return 0.5 * (gram + gram.T)


def lyapunov_norm_bounds(
    problem: OptimalControlProblem, P: np.ndarray, gram: np.ndarray
) -> tuple[float, float]:
    """``k1``, ``k2`` with ``k1‖e‖² ≤ eᵀPe ≤ k2‖e‖²``: the extreme generalised eigenvalues
    of ``(P, G)``. Where the LQR is solved on some coordinates only
    (:meth:`~src.problems.base.OptimalControlProblem.lqr_coordinates` ``T``, a quaternion's
    scalar part left out), ``P`` vanishes off them, and so must the norm: the pair is
    compared on ``T``, ``(TᵀPT, TᵀGT)``, and a norm that weights a left-out coordinate makes
    ``k1 = 0``."""
    T = problem.lqr_coordinates()
    if T is None:
        eigenvalues = scipy.linalg.eigh(P, gram, eigvals_only=True)
        return float(eigenvalues[0]), float(eigenvalues[-1])
    left_out = np.eye(problem.n_states) - T @ T.T
    eigenvalues = scipy.linalg.eigh(T.T @ P @ T, T.T @ gram @ T, eigvals_only=True)
    k1 = 0.0 if np.abs(left_out @ gram @ left_out).max() > 1e-12 else float(eigenvalues[0])
    return k1, float(eigenvalues[-1])


def decrease_rates(
    problem: OptimalControlProblem, lqr: LQR, x: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """``-∂W/∂x · f(x, u) / ‖x - x_f‖²`` per point, ``W = eᵀPe``; with the optimal ``u``
    each is an upper bound on ``k3`` (`eq: converse lyapunov properties`)."""
    x = as_batch(x, problem.n_states, "x")
    e = x - problem.x_f
    w_dot = 2.0 * np.einsum("ni,ij,nj->n", e, lqr.P, problem.dynamics(x, u))
    return -w_dot / problem.norm(x) ** 2


def running_minimum(rates: np.ndarray, counts: Sequence[int]) -> np.ndarray:
    """The estimate of ``k3`` from the first ``N`` rates, for each ``N`` of ``counts``."""
    rates = np.asarray(rates, dtype=float)
    return np.array([rates[: min(int(n), rates.size)].min() for n in counts])


@dataclass(frozen=True)
class UltimateBound:
    """The constants of `eq: converse lyapunov properties` on the ball of ``radius``.

    ``n_samples`` optimal samples inside the ball estimated ``k3`` (``k3_point`` the one that
    attains it)."""

    radius: float
    k1: float
    k2: float
    k3: float
    k4: float
    lipschitz_u: float
    n_samples: int
    k3_point: np.ndarray

    def delta_plus(self, theta: float = 0.5) -> float:
        """``δ⁺ = θ k3 / (L_u k4) · sqrt(k1/k2) · r`` (`eq: ultimate bound error
        condition`), 0 where ``k3 ≤ 0``."""
        if not 0.0 < theta < 1.0:
            raise ValueError(f"theta: must lie in (0, 1), got {theta}")
        if self.k3 <= 0.0:
            return 0.0
        ratio = np.sqrt(self.k1 / self.k2)
        return theta * self.k3 / (self.lipschitz_u * self.k4) * ratio * self.radius

    @property
    def covered_radius(self) -> float:
        """The initial conditions the lemma speaks for: ``‖x0 - x_f‖ < r sqrt(k1/k2)``."""
        return self.radius * float(np.sqrt(self.k1 / self.k2))

    def bound(self, delta: float, theta: float = 0.5) -> float:
        """The ultimate bound ``B = L_u k4 / (θ k3) · sqrt(k2/k1) · δ`` of a controller with
        maximum error ``δ`` (infinite where ``k3 ≤ 0``)."""
        if self.k3 <= 0.0:
            return float("inf")
        return self.lipschitz_u * self.k4 / (theta * self.k3) * np.sqrt(self.k2 / self.k1) * delta


def ultimate_bound(
    problem: OptimalControlProblem,
    lqr: LQR,
    x: np.ndarray,
    u: np.ndarray,
    radius: float,
    min_norm: float = 1e-8,
) -> UltimateBound:
    """The constants of the lemma on the ball ``‖x - x_f‖ ≤ radius``, ``k3`` and ``L_u`` from
    the optimal samples ``(x, u)`` inside it (those nearer ``x_f`` than ``min_norm``, where
    the rate is 0/0, left out)."""
    x = as_batch(x, problem.n_states, "x")
    u = as_batch(u, problem.n_controls, "u")
    gram = norm_gram(problem)
    k1, k2 = lyapunov_norm_bounds(problem, lqr.P, gram)
    norms = problem.norm(x)
    inside = (norms <= radius) & (norms > min_norm)
    if not inside.any():
        raise ValueError(f"no optimal sample inside the ball of radius {radius}")
    x, u = x[inside], u[inside]
    rates = decrease_rates(problem, lqr, x, u)
    worst = int(np.argmin(rates))
    f_u = problem.jac_u(x, u)
    lipschitz = np.sqrt(
        np.linalg.eigvalsh(np.einsum("nki,kl,nlj->nij", f_u, gram, f_u))[:, -1].max()
    )
    return UltimateBound(
        radius=float(radius),
        k1=k1,
        k2=k2,
        k3=float(rates[worst]),
        k4=2.0 * k2,
        lipschitz_u=float(lipschitz),
        n_samples=int(inside.sum()),
        k3_point=x[worst].copy(),
    )
