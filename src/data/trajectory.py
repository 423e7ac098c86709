"""Open-loop optimal trajectories: the container every solver returns, and the LQR warm start."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from src.control.lqr import LQR
from src.problems.base import OptimalControlProblem


class BVPFailure(RuntimeError):
    """A boundary value problem did not converge or its solution failed an acceptance check."""


@dataclass
class Trajectory:
    """An open-loop trajectory sampled at times ``t``.

    ``x``: ``(M, n)`` states, ``lam``: ``(M, n)`` costates ``λ = V_x``, ``u``: ``(M, m)``
    optimal controls, ``V``: ``(M,)`` cost-to-go (`eq: control and value from BVP`).
    """

    t: np.ndarray
    x: np.ndarray
    lam: np.ndarray
    u: np.ndarray
    V: np.ndarray
    horizon: float = 0.0
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return self.t.size

    def cut(self, running_cost: np.ndarray, threshold: float) -> Trajectory:
        """Keep the points up to the first one whose running cost is below ``threshold``."""
        below = np.flatnonzero(running_cost < threshold)
        end = below[0] + 1 if below.size else self.t.size
        return Trajectory(
            self.t[:end],
            self.x[:end],
            self.lam[:end],
            self.u[:end],
            self.V[:end],
            self.horizon,
            dict(self.info),
        )


def lqr_closed_loop_control(problem: OptimalControlProblem, lqr: LQR, x: np.ndarray) -> np.ndarray:
    """``u_f - K e``, clipped to the control bounds when the problem has them."""
    u = lqr.control(x)
    if problem.bounded:
        u = np.clip(u, problem.u_min, problem.u_max)
    return u


def lqr_warm_start(
    problem: OptimalControlProblem,
    lqr: LQR,
    x0: np.ndarray,
    t_final: float,
    rtol: float = 1e-8,
    atol: float = 1e-10,
) -> tuple[Trajectory, float]:
    """Simulate the LQR closed loop from ``x0`` on ``[0, t_final]`` (protocol §2, LQR warm start).

    Returns the trajectory, with ``λ = 2Pe`` and ``V`` the accumulated cost-to-go, and the
    LQR cost ``J_lqr = ∫_0^T L dt + V^LQR(x(T))`` (the last term prices the tail). The
    closed loop is integrated with an implicit method and the exact Jacobian
    ``f_x - f_u K`` because the Burgers closed loop is stiff.
    """
    n = problem.n_states
    x0 = np.asarray(x0, dtype=np.float64)

    def rhs(_t: float, z: np.ndarray) -> np.ndarray:
        x = z[None, :n]
        u = lqr_closed_loop_control(problem, lqr, x)
        return np.concatenate([problem.dynamics(x, u)[0], problem.running_cost(x, u)])

    def jac(_t: float, z: np.ndarray) -> np.ndarray:
        x = z[None, :n]
        u = lqr_closed_loop_control(problem, lqr, x)
        free = np.ones(problem.n_controls)
        if problem.bounded:
            free = ((u[0] > problem.u_min) & (u[0] < problem.u_max)).astype(float)
        du_dx = -lqr.K * free[:, None]
        fx = problem.jac_x(x, u)[0] + problem.jac_u(x, u)[0] @ du_dx
        lx, lu = problem.running_cost_grad(x, u)
        out = np.zeros((n + 1, n + 1))
        out[:n, :n] = fx
        out[n, :n] = lx[0] + lu[0] @ du_dx
        return out

    sol = solve_ivp(
        rhs,
        (0.0, t_final),
        np.concatenate([x0, [0.0]]),
        method="Radau",
        jac=jac,
        rtol=rtol,
        atol=atol,
    )
    if not sol.success:
        raise BVPFailure(f"LQR warm start failed: {sol.message}")
    t, z = sol.t, sol.y.T
    x, cost = z[:, :n], z[:, n]
    # The LQR cost-to-go of the end state accounts for the tail beyond t_final.
    J_lqr = float(cost[-1]) + float(lqr.value(x[-1])[0])
    # The warm-start costate and value are LQR's (protocol §2); V is the cost-to-go.
    traj = Trajectory(
        t=t,
        x=x,
        lam=lqr.costate(x),
        u=lqr_closed_loop_control(problem, lqr, x),
        V=cost[-1] - cost,
        horizon=t_final,
    )
    return traj, J_lqr
