"""The indirect method: the Pontryagin BVP (`eq: BVP`) from an LQR warm start (SPEC 2)."""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_bvp

from src.control.lqr import LQR
from src.data.checks import QUADRATURE_TOL, accept, reached_steady_state
from src.data.collocation import HamiltonianBlocks, initial_layer, solve_collocation
from src.data.solver import SolverSettings
from src.data.trajectory import BVPFailure, Trajectory, lqr_warm_start
from src.problems.base import OptimalControlProblem
from src.runtime import single_threaded


class IndirectSolver:
    """Collocation of the Hamiltonian BVP with horizon continuation.

    Starting at ``T = horizon_initial`` from the LQR closed loop (``λ = 2Pe``), the BVP is
    solved; while ``L`` or ``‖f‖`` at ``T`` exceed ``steady_tol`` the horizon is stretched by
    ``horizon_factor`` reusing the last solution, up to ``horizon_max``. The continuation
    runs on the unrefined warm-start mesh (the steady-state test of the coarse solution
    predicts the fine one's) and again after refinement if the refined end is not steady.
    A geometric layer at ``t = 0`` (``initial_layer_step``) damps stiff modes. The solution
    is then checked (:func:`~src.data.checks.trajectory_failures`) and cut at steady state.
    """

    def __init__(self, problem: OptimalControlProblem, lqr: LQR, settings: SolverSettings):
        self.problem = problem
        self.lqr = lqr
        self.settings = settings
        self.n = problem.n_states
        self.T0 = settings.horizon_initial or problem.horizon_initial
        self.T_max = settings.horizon_max or problem.horizon_max
        self.tol = settings.tol or problem.residual_tol
        layer = settings.initial_layer_step
        self.layer_step = problem.initial_layer_step if layer is None else layer

    # The vector field on y = [x; λ] as the collocation solver wants it.
    def _field(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx, dl, dv, _ = self.problem.hamiltonian_system(y[:, : self.n], y[:, self.n :])
        return np.hstack([dx, dl]), -dv

    def _field_jac(self, y: np.ndarray) -> np.ndarray | HamiltonianBlocks:
        x, lam = y[:, : self.n], y[:, self.n :]
        blocks = self.problem.hamiltonian_jac_blocks(x, lam)
        if blocks is None:
            return self.problem.hamiltonian_jac(x, lam)
        return HamiltonianBlocks(*blocks)

    def _steady(self, y: np.ndarray) -> bool:
        n, p = self.n, self.problem
        u_T = p.optimal_control(y[-1:, :n], y[-1:, n:])
        return reached_steady_state(p, y[-1:, :n], u_T, self.settings.steady_tol)

    def _extend(self, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stretch the horizon by ``horizon_factor`` (capped at ``T_max``), holding the end
        state (it is near ``x_f``) on nodes spaced like the last interval."""
        T = t[-1]
        T_new = min(T * self.settings.horizon_factor, self.T_max)
        h = max(t[-1] - t[-2], (T_new - T) / 50)
        ext = np.linspace(T, T_new, max(2, int(np.ceil((T_new - T) / h)) + 1))[1:]
        return np.concatenate([t, ext]), np.vstack([y, np.repeat(y[-1:], ext.size, axis=0)])

    def _longer(self, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Horizon continuation on the coarse mesh: ``None`` once ``T`` is long enough."""
        if self._steady(y) or t[-1] >= self.T_max:
            return None
        return self._extend(t, y)

    def _solve_fixed_horizon(self, t: np.ndarray, y: np.ndarray, x0: np.ndarray):
        s = self.settings
        if s.backend == "riccati":
            res = solve_collocation(
                self._field,
                self._field_jac,
                t,
                y,
                x0,
                tol=self.tol,
                max_nodes=s.max_nodes,
                quadrature_tol=QUADRATURE_TOL,
                extend=self._longer,
            )
            return res.t, res.y, res.V, res.converged, res.message, res.newton_iterations
        return self._solve_scipy(t, y, x0)

    def _solve_scipy(self, t, y, x0):
        """scipy's ``solve_bvp`` on ``[x; λ; V]`` with analytic ``fun_jac`` and ``bc_jac``."""
        n, p = self.n, self.problem

        def fun(_t, z):
            dx, dl, dv, _ = p.hamiltonian_system(z[:n].T, z[n : 2 * n].T)
            return np.vstack([dx.T, dl.T, dv[None]])

        def fun_jac(_t, z):
            return p.hamiltonian_system_jac(z[:n].T, z[n : 2 * n].T).transpose(1, 2, 0)

        def bc(ya, yb):
            return np.concatenate([ya[:n] - x0, yb[n:]])

        dbc_a = np.zeros((2 * n + 1, 2 * n + 1))
        dbc_b = np.zeros_like(dbc_a)
        dbc_a[np.arange(n), np.arange(n)] = 1.0
        dbc_b[np.arange(n, 2 * n + 1), np.arange(n, 2 * n + 1)] = 1.0
        V_guess = np.zeros((t.size, 1))
        z = np.hstack([y, V_guess]).T
        sol = solve_bvp(
            fun,
            bc,
            t,
            z,
            fun_jac=fun_jac,
            bc_jac=lambda ya, yb: (dbc_a, dbc_b),
            tol=self.tol,
            max_nodes=self.settings.max_nodes,
        )
        return sol.x, sol.y[: 2 * n].T, sol.y[2 * n], sol.status == 0, sol.message, sol.niter

    def solve(self, x0: np.ndarray) -> Trajectory:
        """Solve from ``x0``; raises :class:`BVPFailure` on non-convergence or a failed check.

        Runs single-threaded (:func:`src.runtime.single_threaded`): parallelism is across
        trajectories.
        """
        with single_threaded():
            return self._solve(x0)

    def _solve(self, x0: np.ndarray) -> Trajectory:
        start = time.perf_counter()
        p, s, n = self.problem, self.settings, self.n
        x0 = np.asarray(x0, dtype=np.float64)
        warm, J_lqr = lqr_warm_start(
            p, self.lqr, x0, self.T0, rtol=s.warm_start_rtol, atol=1e-8 * s.warm_start_rtol
        )
        t, y = warm.t, np.hstack([warm.x, warm.lam])
        if self.layer_step:
            t, y = initial_layer(t, y, self.layer_step, s.initial_layer_growth)
        newton = 0
        while True:
            t, y, V, ok, message, its = self._solve_fixed_horizon(t, y, x0)
            newton += its
            if not ok:
                raise BVPFailure(f"BVP did not converge at T={t[-1]:.4g}: {message}")
            if self._steady(y):
                break
            if t[-1] >= self.T_max:
                raise BVPFailure(f"no steady state reached by T_max={self.T_max:g}")
            t, y = self._extend(t, y)
        T = float(t[-1])
        x, lam = y[:, :n], y[:, n:]
        traj = Trajectory(t=t, x=x, lam=lam, u=p.optimal_control(x, lam), V=V, horizon=T)
        traj = accept(p, traj, x0, J_lqr, s.cut_tol)
        traj.info = {
            "horizon": T,
            "nodes": int(t.size),
            "newton_iterations": int(newton),
            "J_lqr": J_lqr,
            "seconds": time.perf_counter() - start,
        }
        return traj
