"""Linear stability at the closed-loop equilibrium (`sec: local stability`, protocol §4.2).

The equilibrium ``x̄`` of ``ẋ = f(x, û(x))`` is found by root finding from ``x_f`` with the
exact closed-loop Jacobian ``𝒜 = f_x + f_u ∂û/∂x`` (`eq: general linearized closed loop
model`); the controller is locally stable iff the search converged and ``𝒜(x̄)`` is Hurwitz.
For a problem whose states live on a manifold (:meth:`~src.problems.base.
OptimalControlProblem.chart_coordinates` ``C``, :meth:`~src.problems.base.
OptimalControlProblem.lift` ``x(z)``), both are found in the chart, ``ż = Cᵀf(x(z), û(x(z)))``
with the Jacobian ``Cᵀ𝒜 ∂x/∂z``: the equilibrium stays on the manifold, and the direction
off it, along which the dynamics conserve the constraint (an eigenvalue 0 for every
controller), is not part of the verdict.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize
from matplotlib.figure import Figure

from src.control import solve_lqr
from src.evaluation.base import Bench, ClosedLoopTest, Outcome
from src.evaluation.pictures import spectrum_figure
from src.problems.base import OptimalControlProblem
from src.simulation.closed_loop import ClosedLoop, FeedbackController


@dataclass
class LinearStability(Outcome):
    """The closed-loop equilibrium and the spectrum of the closed-loop Jacobian there.

    ``converged`` is false when the root search failed (then ``stable`` is false too, and
    ``eigenvalues`` are those at the last iterate). ``eigenvalues`` are sorted by decreasing
    real part; ``max_real`` is the first one's real part.
    """

    equilibrium: np.ndarray
    distance: float
    residual: float
    converged: bool
    eigenvalues: np.ndarray
    max_real: float
    stable: bool
    message: str

    def metrics(self) -> dict[str, float]:
        return {
            "equilibrium_distance": self.distance,
            "equilibrium_residual": self.residual,
            "equilibrium_converged": float(self.converged),
            "max_real_eigenvalue": self.max_real,
            "locally_stable": float(self.stable),
        }

    def record(self) -> dict[str, Any]:
        """The spectrum, as ``[re, im]`` pairs."""
        values = np.asarray(self.eigenvalues, dtype=complex)
        return {"eigenvalues": [[float(v.real), float(v.imag)] for v in values]}

    def pictures(self, bench: Bench, title: str) -> dict[str, Figure]:
        """``spectrum.png``: beside LQR's closed-loop spectrum ``A - BK``."""
        reference = np.linalg.eigvals(solve_lqr(bench.problem).closed_loop_matrix)
        return {"spectrum.png": spectrum_figure(self.eigenvalues, reference, title)}


def linear_stability(
    problem: OptimalControlProblem,
    controller: FeedbackController,
    residual_tol: float = 1e-9,
    xtol: float = 1e-13,
) -> LinearStability:
    """Solve ``f(x, û(x)) = 0`` from ``x_f`` (Powell's hybrid method, exact Jacobian) and
    test ``𝒜(x̄)`` for Hurwitz stability.

    The search counts as converged when it ends at a finite point with
    ``‖f(x̄, û(x̄))‖₂ ≤ residual_tol``, whatever the solver's own status says.
    ``distance`` is ``‖x̄ - x_f‖`` in the problem's norm.
    """
    closed_loop = ClosedLoop.feedback(problem, controller)
    t = np.zeros(1)
    chart = problem.chart_coordinates()

    def state(z: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        return (z, None) if chart is None else problem.lift(z)

    def residual_and_jacobian(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, dx_dz = state(z)
        f, jac = closed_loop.dynamics(t, x[None])[0], closed_loop.jacobian(t, x[None])[0]
        return (f, jac) if chart is None else (chart.T @ f, chart.T @ jac @ dx_dz)

    z_f = problem.x_f if chart is None else chart.T @ problem.x_f
    with np.errstate(all="ignore"):
        try:
            sol = scipy.optimize.root(
                residual_and_jacobian, z_f, jac=True, method="hybr", options={"xtol": xtol}
            )
            z_bar, message = sol.x, str(sol.message)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
            z_bar, message = z_f.copy(), f"root search failed: {exc}"
        x_bar = state(z_bar)[0]
        finite = bool(np.isfinite(x_bar).all())
        if finite:
            f_bar = closed_loop.dynamics(t, x_bar[None])[0]
            jac = residual_and_jacobian(z_bar)[1]
        else:
            f_bar, jac = np.full(1, np.inf), None
    residual = float(np.linalg.norm(f_bar)) if np.isfinite(f_bar).all() else np.inf
    converged = finite and residual <= residual_tol
    if jac is not None and np.isfinite(jac).all():
        eigenvalues = np.linalg.eigvals(jac)
        eigenvalues = eigenvalues[np.argsort(-eigenvalues.real, kind="stable")]
        max_real = float(eigenvalues[0].real)
    else:
        eigenvalues, max_real = np.full(z_f.size, np.nan + 0j), np.nan
    if not converged:
        message = f"no equilibrium found (residual {residual:.3g}): {message}"
    return LinearStability(
        equilibrium=x_bar,
        distance=float(problem.norm(x_bar)[0]) if finite else np.inf,
        residual=residual,
        converged=converged,
        eigenvalues=eigenvalues,
        max_real=max_real,
        stable=bool(converged and max_real < 0.0),
        message=message,
    )


@dataclass(frozen=True)
class LinearStabilityTest(ClosedLoopTest):
    """Protocol §4.2: :func:`linear_stability` at the closed-loop equilibrium."""

    name = "linear_stability"
    protocol = True

    def run(self, bench: Bench, earlier: Mapping[str, Outcome]) -> LinearStability:
        return linear_stability(bench.problem, bench.controller)
