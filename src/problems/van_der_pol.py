"""Van der Pol oscillator with a saturated control (protocol §1.2): small, fast, exercises ``σ``.

ẋ₁ = x₂,   ẋ₂ = μ(1 - x₁²)x₂ - x₁ + b u,   |u| ≤ u_max,   L = ¼x₁² + ½x₂² + 2u².
"""

from __future__ import annotations

from typing import Any

import numpy as np

from src.problems.base import OptimalControlProblem, as_batch


class VanDerPol(OptimalControlProblem):
    """Van der Pol stabilisation with ``|u| ≤ u_max`` (protocol §1.2)."""

    name = "van_der_pol"
    n_states = 2
    n_controls = 1

    def __init__(
        self,
        mu: float = 2.0,
        b: float = 1.5,
        u_max: float = 1.0,
        x_bounds: tuple[float, float] = (3.0, 4.0),
    ) -> None:
        if not u_max > 0:
            raise ValueError(f"u_max: must be positive, got {u_max}")
        if len(x_bounds) != 2 or not all(v > 0 for v in x_bounds):
            raise ValueError(f"x_bounds: must be two positive half-widths, got {x_bounds}")
        self.mu = float(mu)
        self.b = float(b)
        self.x_bounds = tuple(float(v) for v in x_bounds)
        self.x_f = np.zeros(2)
        self.u_f = np.zeros(1)
        self.u_min = np.array([-float(u_max)])
        self.u_max = np.array([float(u_max)])
        self.R = np.array([[2.0]])
        self._q = np.array([0.25, 0.5])

    def config(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "mu": self.mu,
            "b": self.b,
            "u_max": float(self.u_max[0]),
            "x_bounds": list(self.x_bounds),
        }

    def dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = as_batch(x, 2, "x")
        u = as_batch(u, 1, "u")
        x1, x2 = x[:, 0], x[:, 1]
        return np.stack([x2, self.mu * (1 - x1**2) * x2 - x1 + self.b * u[:, 0]], axis=1)

    def jac_x(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = as_batch(x, 2, "x")
        x1, x2 = x[:, 0], x[:, 1]
        jac = np.zeros((x.shape[0], 2, 2))
        jac[:, 0, 1] = 1.0
        jac[:, 1, 0] = -2.0 * self.mu * x1 * x2 - 1.0
        jac[:, 1, 1] = self.mu * (1 - x1**2)
        return jac

    def jac_u(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = as_batch(x, 2, "x")
        jac = np.zeros((x.shape[0], 2, 1))
        jac[:, 1, 0] = self.b
        return jac

    def state_cost(self, x: np.ndarray) -> np.ndarray:
        return np.sum(self._q * x * x, axis=1)

    def state_cost_grad(self, x: np.ndarray) -> np.ndarray:
        return 2.0 * self._q * x

    def state_cost_hess(self, x: np.ndarray) -> np.ndarray:
        return np.broadcast_to(2.0 * np.diag(self._q), (x.shape[0], 2, 2)).copy()

    def costate_curvature(self, x: np.ndarray, u: np.ndarray, lam: np.ndarray) -> np.ndarray:
        x1, x2, l2 = x[:, 0], x[:, 1], lam[:, 1]
        out = np.zeros((x.shape[0], 2, 2))
        out[:, 0, 0] = -2.0 * self.mu * x2 * l2
        out[:, 0, 1] = out[:, 1, 0] = -2.0 * self.mu * x1 * l2
        return out

    def sample_initial_conditions(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Uniform on ``[-3, 3] × [-4, 4]`` (the box is ``x_bounds``)."""
        hi = np.array(self.x_bounds)
        return rng.uniform(-hi, hi, size=(count, 2))

    def sampler_bounds(self) -> np.ndarray:
        """The box ``x_bounds`` itself: the coefficients are the state."""
        hi = np.array(self.x_bounds, dtype=float)
        return np.stack([-hi, hi], axis=1)

    def from_coefficients(self, coefficients: np.ndarray) -> np.ndarray:
        return as_batch(coefficients, 2, "coefficients").copy()

    # ------------------------------------------------------------ enclosures (certification)
    def dynamics_enclosure(self, x, u):
        x1, x2 = x[:, 0], x[:, 1]
        f2 = (1.0 - x1.square()) * x2 * self.mu - x1 + u[:, 0] * self.b
        return type(x).stack([x2, f2], axis=1)

    def jac_x_enclosure(self, x):
        x1, x2 = x[:, 0], x[:, 1]
        zero = x1 * 0.0
        one = zero + 1.0
        row2 = [x1 * x2 * (-2.0 * self.mu) - 1.0, (1.0 - x1.square()) * self.mu]
        return type(x).stack([type(x).stack([zero, one], 1), type(x).stack(row2, 1)], 1)

    # ------------------------------------------------------------ symbolic (direct method)
    def symbolic_dynamics(self, X, U):
        """``f`` on CasADi matrices whose columns are points (``X``: 2 × K, ``U``: 1 × K)."""
        import casadi as ca

        x1, x2 = X[0, :], X[1, :]
        return ca.vertcat(x2, self.mu * (1 - x1 * x1) * x2 - x1 + self.b * U[0, :])

    def symbolic_state_cost(self, X):
        """``q(x)`` per column of a CasADi matrix (1 × K)."""
        return self._q[0] * X[0, :] * X[0, :] + self._q[1] * X[1, :] * X[1, :]
