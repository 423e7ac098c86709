"""The unstable Burgers'-type PDE of the paper (`eq: PS Burgers OCP`), protocol §1.1.

The PDE state is collocated at the ``n`` interior nodes of an ``(n+1)``-interval
Chebyshev–Gauss–Lobatto grid (zero Dirichlet boundaries), giving

    ẋ = -½ D (x∘x) + ν D₂ x + α∘x∘exp(-βx) + B u,     L = Σ_j w_j x_j² + ½|u|²,

with ``D`` and ``D₂ = (D_full D_full)`` restricted to the interior and ``w`` the
Clenshaw–Curtis weights. ``n = 64``, ``m = 2`` in the paper; ``n`` is a parameter so that
tests can run on small grids.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from src.problems.base import OptimalControlProblem, as_batch
from src.problems.chebyshev import (
    chebyshev_differentiation_matrix,
    chebyshev_nodes,
    clenshaw_curtis_weights,
)


def _bump(xi: np.ndarray, lo: float, hi: float, height: float = 25.0) -> np.ndarray:
    """``height·|(ξ - lo)(ξ - hi)|`` on ``lo ≤ ξ ≤ hi``, zero elsewhere."""
    return np.where((xi >= lo) & (xi <= hi), height * np.abs((xi - lo) * (xi - hi)), 0.0)


class Burgers(OptimalControlProblem):
    """Stabilisation of the unstable Burgers'-type PDE (protocol §1.1).

    Parameters
    ----------
    n_states
        Number of interior collocation nodes ``n`` (the grid has ``n + 1`` intervals).
    nu, beta
        Viscosity ``ν`` and the source's decay rate ``β``.
    n_modes
        Number of sine modes of the initial-condition distribution.
    source_amplitude
        The factor of the destabilising source ``α(ξ) = source_amplitude·|(ξ + 1/5)(ξ - 1/5)|``
        on ``|ξ| ≤ 1/5`` (25 in the paper), a parameter so that a plant with another source can
        be built (model error, :mod:`src.evaluation.robustness`).
    """

    name = "burgers"
    n_controls = 2
    implicit_parameters: ClassVar[dict[str, Any]] = {"source_amplitude": 25.0}

    def __init__(
        self,
        n_states: int = 64,
        nu: float = 0.02,
        beta: float = 0.1,
        n_modes: int = 10,
        source_amplitude: float = 25.0,
    ) -> None:
        if int(n_states) < 2:
            raise ValueError(f"n_states: Burgers needs at least 2 nodes, got {n_states}")
        if not nu > 0:
            raise ValueError(f"nu: the viscosity must be positive, got {nu}")
        if int(n_modes) < 1:
            raise ValueError(f"n_modes: must be at least 1, got {n_modes}")
        if not 0 <= source_amplitude < np.inf:
            raise ValueError(
                f"source_amplitude: must be a finite non-negative number, got {source_amplitude}"
            )
        self.n_states = n = int(n_states)
        self.nu = float(nu)
        self.beta = float(beta)
        self.n_modes = int(n_modes)
        self.source_amplitude = float(source_amplitude)
        D_full = chebyshev_differentiation_matrix(n + 1)
        self.xi = chebyshev_nodes(n + 1)[1:-1]
        self.D = D_full[1:-1, 1:-1].copy()
        self.D2 = (D_full @ D_full)[1:-1, 1:-1].copy()
        self.weights = clenshaw_curtis_weights(n + 1)[1:-1].copy()
        self.alpha = _bump(self.xi, -0.2, 0.2, self.source_amplitude)
        self.B = np.stack([_bump(self.xi, -0.8, -0.4), _bump(self.xi, 0.4, 0.8)], axis=1)
        self.R = 0.5 * np.eye(2)
        self.x_f = np.zeros(n)
        self.u_f = np.zeros(2)
        self._linear = self.nu * self.D2

    def config(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "n_states": self.n_states,
            "nu": self.nu,
            "beta": self.beta,
            "n_modes": self.n_modes,
            "source_amplitude": self.source_amplitude,
        }

    def dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = as_batch(x, self.n_states, "x")
        u = as_batch(u, self.n_controls, "u")
        return (
            -0.5 * (x * x) @ self.D.T
            + x @ self._linear.T
            + self.alpha * x * np.exp(-self.beta * x)
            + u @ self.B.T
        )

    def jac_x(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = as_batch(x, self.n_states, "x")
        jac = -self.D[None, :, :] * x[:, None, :] + self._linear
        source = self.alpha * np.exp(-self.beta * x) * (1.0 - self.beta * x)
        idx = np.arange(self.n_states)
        jac[:, idx, idx] += source
        return jac

    def dynamics_vjp(self, x: np.ndarray, u: np.ndarray, lam: np.ndarray) -> np.ndarray:
        x = as_batch(x, self.n_states, "x")
        source = self.alpha * np.exp(-self.beta * x) * (1.0 - self.beta * x)
        return -x * (lam @ self.D) + lam @ self._linear + source * lam

    def jac_u(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = as_batch(x, self.n_states, "x")
        return np.broadcast_to(self.B, (x.shape[0], *self.B.shape)).copy()

    def state_cost(self, x: np.ndarray) -> np.ndarray:
        return np.sum(self.weights * x * x, axis=1)

    def state_cost_grad(self, x: np.ndarray) -> np.ndarray:
        return 2.0 * self.weights * x

    def state_cost_hess(self, x: np.ndarray) -> np.ndarray:
        return np.broadcast_to(
            2.0 * np.diag(self.weights), (x.shape[0], self.n_states, self.n_states)
        ).copy()

    def _curvature_diagonal(self, x: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """The diagonal of ``Σ_k λ_k ∂²f_k/∂x²`` (it has no other entries), ``(N, n)``."""
        b = self.beta
        return -(lam @ self.D) + lam * self.alpha * np.exp(-b * x) * (b * b * x - 2.0 * b)

    def costate_curvature(self, x: np.ndarray, u: np.ndarray, lam: np.ndarray) -> np.ndarray:
        out = np.zeros((x.shape[0], self.n_states, self.n_states))
        idx = np.arange(self.n_states)
        out[:, idx, idx] = self._curvature_diagonal(x, lam)
        return out

    def hamiltonian_jac_blocks(self, x: np.ndarray, lam: np.ndarray):
        """Burgers has the block form: ``B`` constant, no bounds, ``H_xx`` diagonal."""
        x = as_batch(x, self.n_states, "x")
        lam = as_batch(lam, self.n_states, "lam")
        A = self.jac_x(x, np.broadcast_to(self.u_f, (x.shape[0], self.n_controls)))
        # F Fᵀ = B R⁻¹ Bᵀ / 2 with R = L Lᵀ: F = B L⁻ᵀ / √2
        F = np.linalg.solve(np.linalg.cholesky(self.R), self.B.T).T / np.sqrt(2.0)
        return A, F, 2.0 * self.weights + self._curvature_diagonal(x, lam)

    def norm(self, x: np.ndarray) -> np.ndarray:
        """The quadrature norm ``‖x‖_w = sqrt(Σ_j w_j x_j²)`` (protocol §1.1)."""
        e = as_batch(x, self.n_states, "x") - self.x_f
        return np.sqrt(np.sum(self.weights * e * e, axis=1))

    def norm_matrix(self) -> np.ndarray:
        return np.diag(self.weights)

    def sample_initial_conditions(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """``x0(ξ) = Σ_k a_k sin(kπξ)``, ``a_k ~ U(-1, 1)/k``, ``k = 1..n_modes``."""
        k = np.arange(1, self.n_modes + 1)
        return self.from_coefficients(rng.uniform(-1.0, 1.0, size=(count, self.n_modes)) / k)

    def sampler_bounds(self) -> np.ndarray:
        """``a_k ∈ [-1/k, 1/k]``."""
        k = np.arange(1, self.n_modes + 1)
        return np.stack([-1.0 / k, 1.0 / k], axis=1)

    def from_coefficients(self, coefficients: np.ndarray) -> np.ndarray:
        """``x0(ξ_j) = Σ_k a_k sin(kπξ_j)`` at the nodes."""
        k = np.arange(1, self.n_modes + 1)
        a = as_batch(coefficients, self.n_modes, "coefficients")
        return a @ np.sin(np.pi * k[:, None] * self.xi[None, :])

    # ------------------------------------------------------------ enclosures (certification)
    def dynamics_enclosure(self, x, u):
        source = (x * -self.beta).exp() * x * self.alpha
        return (
            x.square().matmul(-0.5 * self.D.T)
            + x.matmul(self._linear.T)
            + source
            + u.matmul(self.B.T)
        )

    def jac_x_enclosure(self, x):
        # ∂/∂x_j of -½ Σ D_ij x_j² is -D_ij x_j; the source's derivative sits on the diagonal
        source = (x * -self.beta).exp() * (1.0 - x * self.beta) * self.alpha
        coupling = x[:, None, :] * -self.D[None]
        return coupling + source[:, :, None] * np.eye(self.n_states) + self._linear

    # ------------------------------------------------------------ symbolic (direct method)
    def symbolic_dynamics(self, X, U):
        """``f`` on CasADi matrices whose columns are points (``X``: n × K, ``U``: m × K)."""
        import casadi as ca

        alpha = ca.DM(self.alpha)
        return (
            -0.5 * ca.mtimes(ca.DM(self.D), X * X)
            + ca.mtimes(ca.DM(self._linear), X)
            + ca.repmat(alpha, 1, X.shape[1]) * X * ca.exp(-self.beta * X)
            + ca.mtimes(ca.DM(self.B), U)
        )

    def symbolic_state_cost(self, X):
        """``q(x)`` per column of a CasADi matrix (1 × K)."""
        import casadi as ca

        return ca.mtimes(ca.DM(self.weights).T, X * X)
