"""The indirect method: the Pontryagin BVP (`eq: BVP`) from an LQR warm start (protocol §2)."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from scipy.integrate import solve_bvp

from src.control.lqr import LQR
from src.data.checks import QUADRATURE_TOL, accept, reached_steady_state
from src.data.collocation import HamiltonianBlocks, initial_layer, solve_collocation
from src.data.trajectory import BVPFailure, Trajectory, lqr_warm_start
from src.problems.base import OptimalControlProblem
from src.runtime import limited_threads
from src.settings import check_fields, require

BACKENDS = ("riccati", "scipy")


@dataclass(frozen=True)
class IndirectSettings:
    """Everything that determines how the indirect method solves a trajectory (all of it is
    in the dataset key). The defaults are the generic ones of ``conf/solver/indirect.yaml``;
    a problem's own values live in ``conf/solver_defaults/indirect/<problem>.yaml``.

    Attributes
    ----------
    backend
        ``riccati`` (the structured Newton solver of :mod:`src.data.collocation`) or
        ``scipy`` (``solve_bvp`` with analytic Jacobians).
    tol
        Relative collocation residual accepted per mesh interval (1e-4, protocol §2; Van der
        Pol 1e-5, whose saturated control needs the finer mesh for the quadrature check).
    max_nodes
        Node cap of the mesh.
    horizon_initial, horizon_max
        Horizon continuation range (30 and 150; Van der Pol 20 and 120).
    horizon_factor
        Stretch of the horizon when the end is not yet at steady state.
    steady_tol
        ``L`` and ``‖f‖`` at ``T`` below which the horizon is long enough.
    cut_tol
        Samples are kept up to the first point whose running cost is below this.
    warm_start_rtol
        Relative tolerance of the LQR warm-start simulation; its steps make the first mesh.
    initial_layer_step, initial_layer_growth
        The geometric mesh layer at ``t = 0`` that damps stiff modes
        (:func:`~src.data.collocation.initial_layer`): its first step (``0``: no layer;
        Burgers 1e-6) and growth ratio.
    """

    method: ClassVar[str] = "indirect"
    config_path: ClassVar[str] = "solver"

    backend: str = "riccati"
    tol: float = 1e-4
    max_nodes: int = 1500
    horizon_initial: float = 30.0
    horizon_max: float = 150.0
    horizon_factor: float = 1.2
    steady_tol: float = 1e-5
    cut_tol: float = 1e-5
    warm_start_rtol: float = 1e-4
    initial_layer_step: float = 0.0
    initial_layer_growth: float = 1.5

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.backend in BACKENDS, self, "backend", f"must be one of {', '.join(BACKENDS)}")
        # collocation residuals are relative: round-off floors them near 1e-12
        require(1e-10 <= self.tol < 1.0, self, "tol", "must lie in [1e-10, 1)")
        require(self.max_nodes >= 10, self, "max_nodes", "must be at least 10")
        require(self.horizon_initial > 0, self, "horizon_initial", "must be positive")
        require(
            self.horizon_max >= self.horizon_initial,
            self,
            "horizon_max",
            f"must be at least horizon_initial ({self.horizon_initial:g})",
        )
        require(self.horizon_factor > 1.0, self, "horizon_factor", "must exceed 1")
        require(self.steady_tol > 0, self, "steady_tol", "must be positive")
        require(self.cut_tol > 0, self, "cut_tol", "must be positive")
        require(0 < self.warm_start_rtol < 1, self, "warm_start_rtol", "must lie in (0, 1)")
        require(self.initial_layer_step >= 0, self, "initial_layer_step", "must be >= 0")
        require(self.initial_layer_growth > 1.0, self, "initial_layer_growth", "must exceed 1")

    def to_dict(self) -> dict[str, Any]:
        """The settings with their ``method``: what the dataset key hashes."""
        return {"method": self.method, **dataclasses.asdict(self)}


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

    def __init__(self, problem: OptimalControlProblem, lqr: LQR, settings: IndirectSettings):
        self.problem = problem
        self.lqr = lqr
        self.settings = settings
        self.n = problem.n_states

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
        """Stretch the horizon by ``horizon_factor`` (capped at ``horizon_max``), holding the end
        state (it is near ``x_f``) on nodes spaced like the last interval."""
        T = t[-1]
        T_new = min(T * self.settings.horizon_factor, self.settings.horizon_max)
        h = max(t[-1] - t[-2], (T_new - T) / 50)
        ext = np.linspace(T, T_new, max(2, int(np.ceil((T_new - T) / h)) + 1))[1:]
        return np.concatenate([t, ext]), np.vstack([y, np.repeat(y[-1:], ext.size, axis=0)])

    def _longer(self, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Horizon continuation on the coarse mesh: ``None`` once ``T`` is long enough."""
        if self._steady(y) or t[-1] >= self.settings.horizon_max:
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
                tol=self.settings.tol,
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
            tol=self.settings.tol,
            max_nodes=self.settings.max_nodes,
        )
        return sol.x, sol.y[: 2 * n].T, sol.y[2 * n], sol.status == 0, sol.message, sol.niter

    def solve(self, x0: np.ndarray, guess: Trajectory | None = None) -> Trajectory:
        """Solve from ``x0``; raises :class:`BVPFailure` on non-convergence or a failed check.

        The collocation starts from the LQR closed loop, or from ``guess``, a solved
        trajectory from a nearby initial condition (its mesh, states and costates; from
        LQR's again if that fails). The LQR closed loop's cost bounds the optimum either way.
        Runs single-threaded (:func:`src.runtime.limited_threads`): parallelism is across
        trajectories.
        """
        with limited_threads(1):
            if guess is not None:
                try:
                    return self._solve(x0, guess)
                except BVPFailure:
                    pass
            return self._solve(x0, None)

    def _solve(self, x0: np.ndarray, guess: Trajectory | None) -> Trajectory:
        start = time.perf_counter()
        p, s, n = self.problem, self.settings, self.n
        x0 = np.asarray(x0, dtype=np.float64)
        warm, J_lqr = lqr_warm_start(
            p,
            self.lqr,
            x0,
            s.horizon_initial,
            rtol=s.warm_start_rtol,
            atol=1e-8 * s.warm_start_rtol,
        )
        t, y = warm.t, np.hstack([warm.x, warm.lam])
        if s.initial_layer_step:
            t, y = initial_layer(t, y, s.initial_layer_step, s.initial_layer_growth)
        if guess is not None:  # the neighbour on the warm start's coarse mesh, held at its end
            known = np.hstack([guess.x, guess.lam])
            y = np.stack([np.interp(t, guess.t, column) for column in known.T], axis=1)
        newton = 0
        while True:
            t, y, V, ok, message, its = self._solve_fixed_horizon(t, y, x0)
            newton += its
            if not ok:
                raise BVPFailure(f"BVP did not converge at T={t[-1]:.4g}: {message}")
            if self._steady(y):
                break
            if t[-1] >= self.settings.horizon_max:
                raise BVPFailure(f"no steady state reached by T_max={s.horizon_max:g}")
            t, y = self._extend(t, y)
        T = float(t[-1])
        x, lam = y[:, :n], y[:, n:]
        traj = Trajectory(t=t, x=x, lam=lam, u=p.optimal_control(x, lam), V=V, horizon=T)
        traj = accept(p, traj, x0, J_lqr, s.cut_tol)
        traj.info = {
            **traj.info,
            "horizon": T,
            "nodes": int(t.size),
            "newton_iterations": int(newton),
            "J_lqr": J_lqr,
            "seconds": time.perf_counter() - start,
        }
        return traj
