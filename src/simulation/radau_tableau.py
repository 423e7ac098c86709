"""The Radau IIA(5) collocation method's coefficients, derived from its nodes, and the constants
of the batched integrator's implementation (:mod:`src.simulation.radau`): the eigenbasis of
``A⁻¹`` for the simplified Newton iteration, the embedded error estimate, the dense output
(Hairer & Wanner, *Solving ODEs II*, IV.8)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RadauTableau:
    """Radau IIA (3 stages) and the constants of its implementation, derived from the nodes.

    ``T`` maps the transformed Newton variables to the stage increments ``Z = T W``; ``A⁻¹``
    is ``T diag(μ_r, [[α, β], [-β, α]]) T⁻¹``, so the complex system uses ``μ_c = α - iβ``.
    ``E`` gives the error estimate ``(μ_r/h - J)⁻¹ (f(y_n) + Zᵀ E / h)``; ``P`` the dense
    output ``y(t_n + s h) = y_n + Σ_k (Pᵀ Z)_k s^(k+1)``.
    """

    c: np.ndarray
    A: np.ndarray
    T: np.ndarray
    TI: np.ndarray
    mu_real: float
    mu_complex: complex
    E: np.ndarray
    P: np.ndarray


def radau_tableau() -> RadauTableau:
    """The Radau IIA(5) collocation: nodes ``(4 ∓ √6)/10, 1``, ``A_ij = ∫₀^{c_i} ℓ_j``."""
    c = np.array([(4.0 - np.sqrt(6.0)) / 10.0, (4.0 + np.sqrt(6.0)) / 10.0, 1.0])
    A = np.empty((3, 3))
    for j in range(3):
        others = np.delete(c, j)
        lagrange = np.poly1d(np.poly(others)) / np.prod(c[j] - others)
        integral = lagrange.integ()
        A[:, j] = integral(c) - integral(0.0)
    eigenvalues, vectors = np.linalg.eig(np.linalg.inv(A))
    real = int(np.argmin(np.abs(eigenvalues.imag)))
    pair = int(np.argmax(eigenvalues.imag))
    mu_real = float(eigenvalues[real].real)
    alpha, beta = eigenvalues[pair].real, eigenvalues[pair].imag
    T = np.column_stack([vectors[:, real].real, vectors[:, pair].real, vectors[:, pair].imag])
    # Embedded quadrature of order 3 with weight γ₀ = 1/μ_r on f(y_n):
    # Σ b̂_i c_i^(k-1) = 1/k - γ₀ δ_k1; its difference from y_{n+1} is γ₀ h f_n + (b̂ - b)ᵀ A⁻¹ Z.
    gamma0 = 1.0 / mu_real
    b_hat = np.linalg.solve(np.vstack([np.ones(3), c, c**2]), [1.0 - gamma0, 0.5, 1.0 / 3.0])
    E = mu_real * np.linalg.solve(A.T, b_hat - A[2])
    powers = np.column_stack([c, c**2, c**3])  # y(c_i) - y_n = Σ_k q_k c_i^k
    return RadauTableau(
        c=c,
        A=A,
        T=T,
        TI=np.linalg.inv(T),
        mu_real=mu_real,
        mu_complex=complex(alpha, -beta),
        E=E,
        P=np.linalg.inv(powers),
    )


TABLEAU = radau_tableau()


def rms(a: np.ndarray) -> np.ndarray:
    """Root mean square over every axis but the first."""
    return np.sqrt(np.mean(a.reshape(a.shape[0], -1) ** 2, axis=1))
