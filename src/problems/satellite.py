"""Rigid satellite attitude control with saturated torques (the authors' third example).

The state is the attitude quaternion, scalar first, and the body rates,
``x = (q0, q1, q2, q3, ω1, ω2, ω3)``; the control the three torques, ``|u_i| ≤ u_max``:

    q̇0 = -½ ωᵀq,   q̇ = ½(q0 ω - ω × q),   ω̇ = -J⁻¹(ω × Jω + u),
    L = ½(w_q ‖q‖² + w_ω ‖ω‖²) + ½ w_u ‖u‖²,

``q = (q1, q2, q3)`` the quaternion's vector part (the cost ignores ``q0``). The goal is
``x_f = (1, 0, …, 0)``. The dynamics keep ``‖(q0, q)‖`` constant, so the state stays on the
unit sphere it starts on; at ``x_f`` the scalar part ``q0`` is neither controllable nor seen
by the cost (its row and column of the linearisation vanish), which is why the LQR is solved
on the chart's six coordinates ``(q, ω)`` (:meth:`Satellite.chart_coordinates`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from src.problems.base import OptimalControlProblem, as_batch

#: The inertia matrix of the authors' example (kg m²).
INERTIA = ((59.22, -1.14, -0.8), (-1.14, 40.56, 0.1), (-0.8, 0.1, 57.6))


def cross_matrix(v: np.ndarray) -> np.ndarray:
    """``[v]×`` with ``[v]× w = v × w``, for a batch ``(N, 3) → (N, 3, 3)``."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


class Satellite(OptimalControlProblem):
    """Attitude stabilisation of a rigid satellite with saturated torques.

    Parameters
    ----------
    inertia
        The inertia matrix ``J`` (symmetric positive definite), rows.
    u_max
        The torque bound, per axis.
    w_q, w_omega, w_u
        Weights of the quaternion's vector part, the rates and the torques in ``L``.
    max_rate_deg
        Initial rates are uniform in ``±max_rate_deg`` degrees per second, per axis.
    """

    name = "satellite"
    n_states = 7
    n_controls = 3
    state_names = ("q0", "q1", "q2", "q3", "ω1", "ω2", "ω3")

    def __init__(
        self,
        inertia: tuple[tuple[float, ...], ...] = INERTIA,
        u_max: float = 0.3,
        w_q: float = 1.0,
        w_omega: float = 1.0,
        w_u: float = 1.0,
        max_rate_deg: float = 5.0,
    ) -> None:
        J = np.asarray(inertia, dtype=float)
        if J.shape != (3, 3) or not np.allclose(J, J.T):
            raise ValueError(f"inertia: must be a symmetric 3 × 3 matrix, got {inertia}")
        if not np.all(np.linalg.eigvalsh(J) > 0):
            raise ValueError(f"inertia: must be positive definite, got {inertia}")
        if not u_max > 0:
            raise ValueError(f"u_max: must be positive, got {u_max}")
        for name, value in (("w_q", w_q), ("w_omega", w_omega), ("w_u", w_u)):
            if not value > 0:
                raise ValueError(f"{name}: must be positive, got {value}")
        if not max_rate_deg >= 0:
            raise ValueError(f"max_rate_deg: must be non-negative, got {max_rate_deg}")
        self.J = J
        self.J_inv = np.linalg.inv(J)
        self.w_q, self.w_omega, self.w_u = float(w_q), float(w_omega), float(w_u)
        self.max_rate_deg = float(max_rate_deg)
        self.x_f = np.array([1.0, 0, 0, 0, 0, 0, 0])
        self.u_f = np.zeros(3)
        self.u_min = np.full(3, -float(u_max))
        self.u_max = np.full(3, float(u_max))
        self.R = 0.5 * self.w_u * np.eye(3)
        self._weights = np.array([0.0, *[0.5 * self.w_q] * 3, *[0.5 * self.w_omega] * 3])
        self._B = np.vstack([np.zeros((4, 3)), -self.J_inv])

    def config(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "inertia": [list(map(float, row)) for row in self.J],
            "u_max": float(self.u_max[0]),
            "w_q": self.w_q,
            "w_omega": self.w_omega,
            "w_u": self.w_u,
            "max_rate_deg": self.max_rate_deg,
        }

    @staticmethod
    def _parts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return x[:, 0], x[:, 1:4], x[:, 4:7]

    def dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = as_batch(x, 7, "x")
        u = as_batch(u, 3, "u")
        q0, q, w = self._parts(x)
        Jw = w @ self.J.T
        return np.hstack(
            [
                -0.5 * np.sum(w * q, axis=1, keepdims=True),
                0.5 * (q0[:, None] * w - np.cross(w, q)),
                -(np.cross(w, Jw) + u) @ self.J_inv.T,
            ]
        )

    def jac_x(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = as_batch(x, 7, "x")
        q0, q, w = self._parts(x)
        jac = np.zeros((x.shape[0], 7, 7))
        jac[:, 0, 1:4] = -0.5 * w
        jac[:, 0, 4:7] = -0.5 * q
        jac[:, 1:4, 0] = 0.5 * w
        jac[:, 1:4, 1:4] = -0.5 * cross_matrix(w)
        jac[:, 1:4, 4:7] = 0.5 * (q0[:, None, None] * np.eye(3) + cross_matrix(q))
        # ∂(ω × Jω)/∂ω = [ω]× J - [Jω]×
        gyro = cross_matrix(w) @ self.J - cross_matrix(w @ self.J.T)
        jac[:, 4:7, 4:7] = -self.J_inv @ gyro
        return jac

    def jac_u(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = as_batch(x, 7, "x")
        return np.broadcast_to(self._B, (x.shape[0], 7, 3)).copy()

    def state_cost(self, x: np.ndarray) -> np.ndarray:
        e = as_batch(x, 7, "x") - self.x_f
        return np.sum(self._weights * e * e, axis=1)

    def state_cost_grad(self, x: np.ndarray) -> np.ndarray:
        return 2.0 * self._weights * (as_batch(x, 7, "x") - self.x_f)

    def state_cost_hess(self, x: np.ndarray) -> np.ndarray:
        x = as_batch(x, 7, "x")
        return np.broadcast_to(2.0 * np.diag(self._weights), (x.shape[0], 7, 7)).copy()

    def costate_curvature(self, x: np.ndarray, u: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """``Σ_k λ_k ∂²f_k/∂x²``: bilinear in ``(q0, q)`` and ``ω``, quadratic in ``ω``."""
        x = as_batch(x, 7, "x")
        lam = as_batch(lam, 7, "lam")
        l0, lq, lw = lam[:, 0], lam[:, 1:4], lam[:, 4:7]
        mu = lw @ self.J_inv  # (J⁻ᵀ λ_ω) as rows; J⁻¹ is symmetric
        out = np.zeros((x.shape[0], 7, 7))
        out[:, 0, 4:7] = out[:, 4:7, 0] = 0.5 * lq
        qw = -0.5 * (l0[:, None, None] * np.eye(3) + cross_matrix(lq))
        out[:, 1:4, 4:7] = qw
        out[:, 4:7, 1:4] = qw.transpose(0, 2, 1)
        out[:, 4:7, 4:7] = cross_matrix(mu) @ self.J - self.J @ cross_matrix(mu)
        return out

    def norm(self, x: np.ndarray) -> np.ndarray:
        """``√(‖q‖² + ‖ω‖²)``, the distance from ``x_f`` in the coordinates ``(q, ω)`` (the
        authors' ``dist`` of their sampler); ``q0`` follows from ``q`` on the unit sphere."""
        e = as_batch(x, 7, "x") - self.x_f
        return np.sqrt(np.sum(e[:, 1:] ** 2, axis=1))

    def norm_matrix(self) -> np.ndarray:
        """:meth:`norm` leaves out ``q0``: the identity without its first entry."""
        return np.diag([0.0, 1, 1, 1, 1, 1, 1])

    def chart_coordinates(self) -> np.ndarray:
        """The coordinates ``(q, ω)`` (columns of the identity): near ``x_f`` the unit sphere
        is the graph ``q0 = √(1 - ‖q‖²)``."""
        return np.eye(7)[:, 1:]

    def lift(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(√(1 - ‖q‖²), q, ω)`` and its Jacobian in ``(q, ω)``."""
        z = np.asarray(z, dtype=float)
        q = z[:3]
        q0 = np.sqrt(max(1.0 - float(q @ q), 0.0))
        jac = np.vstack([np.zeros((1, 6)), np.eye(6)])
        jac[0, :3] = -q / q0 if q0 > 0 else np.nan
        return np.concatenate([[q0], z]), jac

    def constraint_violation(self, x: np.ndarray) -> np.ndarray:
        """``|‖(q0, q)‖ - 1|``."""
        return np.abs(np.linalg.norm(as_batch(x, 7, "x")[:, :4], axis=1) - 1.0)

    def project(self, x: np.ndarray) -> np.ndarray:
        """The quaternion normalised, the rates as they are."""
        x = as_batch(x, 7, "x").copy()
        x[:, :4] /= np.linalg.norm(x[:, :4], axis=1, keepdims=True)
        return x

    def sample_initial_conditions(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Euler angles (roll, pitch, yaw) uniform on ``[-π, π] × [-π/2, π/2] × [-π, π]`` as a
        unit quaternion with ``q0 ≥ 0``; rates uniform in ``±max_rate_deg`` °/s per axis."""
        bounds = self.sampler_bounds()
        return self.from_coefficients(rng.uniform(bounds[:, 0], bounds[:, 1], (count, 6)))

    def sampler_bounds(self) -> np.ndarray:
        """The three Euler angles, then the three rates (rad/s)."""
        rate = np.deg2rad(self.max_rate_deg)
        half = np.array([np.pi, np.pi / 2, np.pi, rate, rate, rate])
        return np.stack([-half, half], axis=1)

    def from_coefficients(self, coefficients: np.ndarray) -> np.ndarray:
        """``(roll, pitch, yaw, ω1, ω2, ω3)`` to states: the rotation as a quaternion, its
        sign chosen so that ``q0 ≥ 0``."""
        a = as_batch(coefficients, 6, "coefficients")
        c, s = np.cos(a[:, :3] / 2), np.sin(a[:, :3] / 2)
        quaternion = np.stack(
            [
                c[:, 0] * c[:, 1] * c[:, 2] + s[:, 0] * s[:, 1] * s[:, 2],
                s[:, 0] * c[:, 1] * c[:, 2] - c[:, 0] * s[:, 1] * s[:, 2],
                c[:, 0] * s[:, 1] * c[:, 2] + s[:, 0] * c[:, 1] * s[:, 2],
                c[:, 0] * c[:, 1] * s[:, 2] - s[:, 0] * s[:, 1] * c[:, 2],
            ],
            axis=1,
        )
        quaternion *= np.where(quaternion[:, :1] < 0, -1.0, 1.0)
        return np.hstack([quaternion, a[:, 3:]])

    def sample_at_norm(self, rng: np.random.Generator, count: int, radius: float) -> np.ndarray:
        """States at ``norm = radius`` on the unit sphere (the authors' ``dist`` rule): up to
        1 the rotation alone carries it (``‖q‖ = radius``, no rates), beyond it ``‖q‖ = 1``
        (a half turn) and the rates the rest, ``‖ω‖ = √(radius² - 1)``, in the sampled
        directions."""
        x = self.sample_initial_conditions(rng, count)
        q, w = x[:, 1:4], x[:, 4:7]
        q_norm, w_norm = min(radius, 1.0), np.sqrt(max(radius**2 - 1.0, 0.0))
        q = q * (q_norm / np.linalg.norm(q, axis=1, keepdims=True))
        w = w * (w_norm / np.linalg.norm(w, axis=1, keepdims=True)) if w_norm else 0.0 * w
        q0 = np.sqrt(np.clip(1.0 - np.sum(q * q, axis=1, keepdims=True), 0.0, None))
        return np.hstack([q0, q, w])
