"""The direct method: Radau collocation of the OCP, solved by IPOPT through CasADi.

On a geometric mesh of ``N`` intervals over ``[0, T]`` (the first interval
``first_interval / N``; grading matters because the solution decays exponentially) the state
is a degree-``d`` polynomial per interval, collocated at the Radau points, with controls at
the collocation points. All collocation points form one ``n × Nd`` CasADi ``MX`` matrix, so
the constraints are a handful of dense constant-matrix products, and ``x0`` is a parameter:
one NLP per mesh serves every initial condition.

The costates come from the multipliers ``μ_kj`` of the collocation equations
``Σ_r C_rj X_kr - h_k f(X_kj, U_kj) = 0`` (covector mapping): ``λ(t_kj) = -μ_kj / b_j``
with ``b`` the Radau quadrature weights, and ``λ(0)`` is minus the multiplier of
``x(0) = x0``. ``V`` is the collocation's cost-to-go.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.sparse
from scipy.optimize import brentq

from src.control.lqr import LQR
from src.data.checks import accept, reached_steady_state
from src.data.trajectory import BVPFailure, Trajectory, lqr_warm_start
from src.problems.base import OptimalControlProblem
from src.settings import check_fields, require


@dataclass(frozen=True)
class DirectSettings:
    """Everything that determines how the direct method solves a trajectory (all of it is in
    the dataset key; ``conf/solver/direct.yaml``).

    Attributes
    ----------
    intervals, degree
        Mesh intervals ``N`` and the Radau degree.
    horizon
        The fixed horizon ``T``.
    first_interval
        The first interval of the geometric mesh, as a multiple of ``1/N``.
    steady_tol
        ``L`` and ``‖f‖`` at ``T`` below which the solution counts as having reached a
        steady state (else it is rejected).
    cut_tol
        Samples are kept up to the first point whose running cost is below this.
    """

    method: ClassVar[str] = "direct"
    config_path: ClassVar[str] = "solver"

    intervals: int = 60
    degree: int = 3
    horizon: float = 60.0
    first_interval: float = 1.0
    steady_tol: float = 1e-5
    cut_tol: float = 1e-5

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.intervals >= 1, self, "intervals", "must be at least 1")
        require(self.degree >= 1, self, "degree", "must be at least 1")
        require(self.horizon > 0, self, "horizon", "must be positive")
        require(self.first_interval > 0, self, "first_interval", "must be positive")
        require(self.steady_tol > 0, self, "steady_tol", "must be positive")
        require(self.cut_tol > 0, self, "cut_tol", "must be positive")

    def to_dict(self) -> dict[str, Any]:
        """The settings with their ``method``: what the dataset key hashes."""
        return {"method": self.method, **dataclasses.asdict(self)}


def geometric_mesh(horizon: float, intervals: int, first: float) -> np.ndarray:
    """``intervals + 1`` nodes on ``[0, horizon]`` whose steps grow geometrically from ``first``."""
    if first * intervals >= horizon:
        return np.linspace(0.0, horizon, intervals + 1)
    # the root is at most (horizon / first)^(1 / (intervals - 1)); [1, 10] is kept where 10
    # to the power intervals is finite, so that the meshes made so far keep their bits
    upper = 10.0 if intervals <= 300 else (horizon / first) ** (1.0 / (intervals - 1))
    ratio = brentq(lambda r: first * (r**intervals - 1) / (r - 1) - horizon, 1 + 1e-12, upper)
    steps = first * ratio ** np.arange(intervals)
    return np.concatenate([[0.0], np.cumsum(steps) * horizon / steps.sum()])


def radau_tableau(degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radau IIA points ``τ``, differentiation matrix ``C`` and integration matrix ``A``.

    ``C[r, j] = ℓ_r'(τ_j)`` for the Lagrange basis on ``(0, τ_1, ..., τ_d)``;
    ``A[j, r] = ∫_0^{τ_j} ℓ̃_r`` for the basis on ``(τ_1, ..., τ_d)`` (the Butcher matrix),
    whose last row is the quadrature weights ``b``.
    """
    import casadi as ca

    tau = np.array(ca.collocation_points(degree, "radau"))
    nodes = np.concatenate([[0.0], tau])
    C = np.zeros((degree + 1, degree))
    for r in range(degree + 1):
        others = np.delete(nodes, r)
        poly = np.poly1d(others, r=True) / np.prod(nodes[r] - others)
        C[r] = np.polyder(poly)(tau)
    A = np.zeros((degree, degree))
    for r in range(degree):
        others = np.delete(tau, r)
        poly = np.polyint(np.poly1d(others, r=True) / np.prod(tau[r] - others))
        A[:, r] = poly(tau) - poly(0.0)
    return tau, C, A


class DirectSolver:
    """Radau collocation + IPOPT (protocol §2's accepted second solver)."""

    def __init__(self, problem: OptimalControlProblem, lqr: LQR, settings: DirectSettings):
        self.problem = problem
        self.lqr = lqr
        self.settings = settings
        self.mesh = geometric_mesh(
            settings.horizon,
            settings.intervals,
            settings.first_interval / settings.intervals,
        )
        self.tau, self.C, self.A = radau_tableau(settings.degree)
        h = np.diff(self.mesh)
        self.h = h
        self.t_stage = (self.mesh[:-1, None] + h[:, None] * self.tau[None, :]).ravel()
        self._nlp = None

    def _build(self):
        import casadi as ca

        p, d = self.problem, self.settings.degree
        n, m, N = p.n_states, p.n_controls, self.settings.intervals
        K = N * d
        X0 = ca.MX.sym("X0", n, 1)
        Xs = ca.MX.sym("X", n, K)
        U = ca.MX.sym("U", m, K)
        x0 = ca.MX.sym("x0", n, 1)
        # Stage derivative Σ_r C_rj X_kr as one product with a constant sparse matrix acting on
        # [X0, X_11, ..., X_Nd]; the start of interval k > 0 is the last stage of k - 1.
        Cb = np.zeros((1 + K, K))
        for k in range(N):
            start = 0 if k == 0 else 1 + k * d - 1
            for j in range(d):
                Cb[start, k * d + j] += self.C[0, j]
                for r in range(1, d + 1):
                    Cb[1 + k * d + r - 1, k * d + j] += self.C[r, j]
        Xall = ca.horzcat(X0, Xs)
        hrow = ca.DM(np.repeat(self.h, d)).T
        f = p.symbolic_dynamics(Xs, U)
        G = ca.mtimes(Xall, ca.DM(scipy.sparse.csc_matrix(Cb))) - f * ca.repmat(hrow, n, 1)
        w = np.repeat(self.h, d) * np.tile(self.A[-1], N)
        du = U - ca.repmat(ca.DM(p.u_f), 1, K)
        Rdu = ca.mtimes(ca.DM(p.R), du)
        L = p.symbolic_state_cost(Xs) + ca.sum1(du * Rdu)
        J = ca.mtimes(L, ca.DM(w))
        g = ca.vertcat(X0 - x0, ca.vec(G))
        z = ca.vertcat(X0, ca.vec(Xs), ca.vec(U))
        opts = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-10,
            "ipopt.max_iter": 200,
            "ipopt.mumps_pivot_order": 6,
            "ipopt.mumps_pivtol": 1e-2,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_init": 1e-8,
        }
        self._nlp = ca.nlpsol("radau", "ipopt", {"x": z, "p": x0, "f": J, "g": g}, opts)
        self._L = ca.Function("L", [Xs, U], [L])
        lb = np.full(n + n * K + m * K, -np.inf)
        ub = -lb
        if p.bounded:
            lb[n + n * K :] = np.tile(p.u_min, K)
            ub[n + n * K :] = np.tile(p.u_max, K)
        self._bounds = lb, ub
        self._ng = n + n * K

    def solve(self, x0: np.ndarray, guess: Trajectory | None = None) -> Trajectory:
        """Solve from ``x0``; raises :class:`BVPFailure` if IPOPT fails or a check fails.
        The NLP starts from the LQR closed loop on its fixed mesh; ``guess`` is not used."""
        start = time.perf_counter()
        if self._nlp is None:
            self._build()
        p, s, d = self.problem, self.settings, self.settings.degree
        n, m, N = p.n_states, p.n_controls, s.intervals
        K = N * d
        x0 = np.asarray(x0, dtype=np.float64)
        warm, J_lqr = lqr_warm_start(p, self.lqr, x0, s.horizon, rtol=1e-6, atol=1e-12)
        Xg = np.stack([np.interp(self.t_stage, warm.t, warm.x[:, i]) for i in range(n)])
        Ug = self.lqr.control(Xg.T).T
        if p.bounded:
            Ug = np.clip(Ug.T, p.u_min, p.u_max).T
        lam_g = self.lqr.costate(Xg.T).T  # λ = 2Pe, so μ_kj = -b_j λ_kj
        b = np.tile(self.A[-1], N)
        mu = -lam_g * b[None, :]
        nu = -self.lqr.costate(x0)[0]
        z0 = np.concatenate([x0, Xg.T.ravel(), Ug.T.ravel()])
        lb, ub = self._bounds
        sol = self._nlp(
            x0=z0,
            p=x0,
            lbx=lb,
            ubx=ub,
            lbg=0.0,
            ubg=0.0,
            lam_g0=np.concatenate([nu, mu.T.ravel()]),
        )
        stats = self._nlp.stats()
        if not stats["success"]:
            raise BVPFailure(f"IPOPT failed: {stats['return_status']}")
        z = np.array(sol["x"]).ravel()
        lam_all = np.array(sol["lam_g"]).ravel()
        X = z[n : n + n * K].reshape(K, n)
        U = z[n + n * K :].reshape(K, m)
        lam0 = -lam_all[:n]
        lam = -lam_all[n:].reshape(K, n) / b[:, None]
        # Cost-to-go: V(t_k) by quadrature, V(t_kj) = V(t_k) - h_k Σ_r A_jr L_kr.
        L = np.array(self._L(X.T, U.T)).ravel().reshape(N, d)
        per_interval = self.h * (L @ self.A[-1])
        V_start = np.concatenate([np.cumsum(per_interval[::-1])[::-1], [0.0]])
        V_stage = V_start[:-1, None] - self.h[:, None] * (L @ self.A.T)
        u0 = p.optimal_control(x0, lam0)[0]
        traj = Trajectory(
            t=np.concatenate([[0.0], self.t_stage]),
            x=np.vstack([x0, X]),
            lam=np.vstack([lam0, lam]),
            u=np.vstack([u0, U]),
            V=np.concatenate([[V_start[0]], V_stage.ravel()]),
            horizon=s.horizon,
        )
        if not reached_steady_state(p, traj.x[-1:], traj.u[-1:], s.steady_tol):
            raise BVPFailure(f"no steady state reached by T={s.horizon:g}")
        traj = accept(p, traj, x0, J_lqr, s.cut_tol)
        traj.info = {
            **traj.info,
            "horizon": s.horizon,
            "nodes": int(traj.t.size),
            "ipopt_iterations": int(stats["iter_count"]),
            "J_lqr": J_lqr,
            "seconds": time.perf_counter() - start,
        }
        return traj
