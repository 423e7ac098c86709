"""Acceptance checks of an open-loop optimal trajectory (protocol §2)."""

from __future__ import annotations

import dataclasses

import numpy as np

from src.data.trajectory import BVPFailure, Trajectory
from src.problems.base import OptimalControlProblem

#: Relative agreement required between V(0) and the trapezoidal ∫L dt over the samples.
QUADRATURE_TOL = 1e-3
#: How far a solved trajectory's states may be off the problem's state manifold before they
#: are projected onto it (the collocation conserves a first integral only to its tolerance).
CONSTRAINT_TOL = 1e-6


def reached_steady_state(
    problem: OptimalControlProblem, x: np.ndarray, u: np.ndarray, tol: float
) -> bool:
    """Whether ``L(x, u) ≤ tol`` and ``‖f(x, u)‖₂ ≤ tol`` (the end of a long enough horizon)."""
    L = problem.running_cost(x, u)[0]
    f = np.linalg.norm(problem.dynamics(x, u)[0])
    return bool(L <= tol and f <= tol)


def accept(
    problem: OptimalControlProblem, traj: Trajectory, x0: np.ndarray, J_lqr: float, cut_tol: float
) -> Trajectory:
    """Raise :class:`BVPFailure` if ``traj`` fails a check, else return it cut at steady state,
    its states projected onto the problem's manifold where it has one (the drift they had,
    ``info["constraint_drift"]``, within :data:`CONSTRAINT_TOL`)."""
    failures = trajectory_failures(problem, traj, x0, J_lqr)
    if failures:
        raise BVPFailure("; ".join(failures))
    if problem.chart_coordinates() is not None:
        drift = float(problem.constraint_violation(traj.x).max())
        info = {**traj.info, "constraint_drift": drift}
        traj = dataclasses.replace(traj, x=problem.project(traj.x), info=info)
    return traj.cut(problem.running_cost(traj.x, traj.u), cut_tol)


def trajectory_failures(
    problem: OptimalControlProblem,
    traj: Trajectory,
    x0: np.ndarray,
    J_lqr: float,
    hamiltonian_tol: float = 1e-4,
    quadrature_tol: float = QUADRATURE_TOL,
    lqr_slack: float = 1e-4,
) -> list[str]:
    """The acceptance checks a trajectory fails; an empty list means it is accepted.

    - ``x(0) = x0``;
    - ``|H| ≤ hamiltonian_tol · L(x0, u0)`` all along (``H`` is constant, and zero at the
      equilibrium, on an infinite-horizon optimal trajectory);
    - ``V(0)`` within ``quadrature_tol`` (relative) of the trapezoidal ``∫ L dt``;
    - ``V(0) ≤ J_lqr (1 + lqr_slack)``: the optimum is no worse than LQR;
    - the states within :data:`CONSTRAINT_TOL` of the problem's manifold, where it has one;
    - all values finite.
    """
    failures = []
    arrays = (traj.t, traj.x, traj.lam, traj.u, traj.V)
    if not all(np.all(np.isfinite(a)) for a in arrays):
        return ["non-finite values"]
    x0 = np.asarray(x0, dtype=np.float64)
    gap = np.abs(traj.x[0] - x0).max()
    if gap > 1e-8 * max(1.0, np.abs(x0).max()):
        failures.append(f"x(0) differs from x0 by {gap:.2e}")
    L = problem.running_cost(traj.x, traj.u)
    H = problem.hamiltonian(traj.x, traj.lam, traj.u)
    worst_H = np.abs(H).max()
    if worst_H > hamiltonian_tol * L[0]:
        failures.append(
            f"|H| reaches {worst_H:.2e} > {hamiltonian_tol:g}·L(x0,u0) "
            f"= {hamiltonian_tol * L[0]:.2e}"
        )
    integral = np.trapezoid(L, traj.t)
    if abs(traj.V[0] - integral) > quadrature_tol * abs(traj.V[0]):
        failures.append(f"V(0) = {traj.V[0]:.6g} but the trapezoidal ∫L dt = {integral:.6g}")
    if traj.V[0] > J_lqr * (1.0 + lqr_slack):
        failures.append(f"V(0) = {traj.V[0]:.6g} exceeds the LQR cost {J_lqr:.6g}")
    drift = float(problem.constraint_violation(traj.x).max())
    if drift > CONSTRAINT_TOL:
        failures.append(f"the states leave the problem's manifold by {drift:.2e}")
    return failures
