"""Open-loop optimal control solvers behind one interface (SPEC 2).

``make_solver(problem, lqr, settings)`` returns an object whose ``solve(x0)`` gives an accepted
:class:`~src.data.trajectory.Trajectory` or raises :class:`~src.data.trajectory.BVPFailure`.
Two methods:

- ``indirect`` (default, the paper's): the Pontryagin BVP by collocation with residual
  control, mesh refinement and horizon continuation, from the LQR warm start;
- ``direct``: Radau collocation of the OCP solved by IPOPT through CasADi, costates from the
  multipliers of the collocation equations.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from src.control.lqr import LQR
from src.data.trajectory import Trajectory
from src.problems.base import OptimalControlProblem
from src.runtime import reuse_freed_memory
from src.settings import settings_from_dict

METHODS = ("indirect", "direct")
INDIRECT_BACKENDS = ("riccati", "scipy")


@dataclass(frozen=True)
class SolverSettings:
    """Everything that determines how trajectories are solved (part of the cache key).

    Attributes
    ----------
    method
        ``indirect`` or ``direct``.
    backend
        Indirect only: ``riccati`` (the structured Newton solver of
        :mod:`src.data.collocation`) or ``scipy`` (``solve_bvp`` with analytic Jacobians).
    tol
        Relative collocation residual accepted per mesh interval (indirect); ``None`` takes
        the problem's ``residual_tol`` (1e-4 Burgers as SPEC 2, 1e-5 Van der Pol, whose
        saturated control needs the finer mesh for the quadrature check).
    max_nodes
        Node cap of the indirect mesh.
    horizon_initial, horizon_max
        Horizon continuation range; ``None`` takes the problem's (30/150 Burgers, 20/120 VdP).
    horizon_factor
        Stretch of the horizon when the end is not yet at steady state.
    steady_tol
        ``L`` and ``‖f‖`` at ``T`` below which the horizon is long enough.
    cut_tol
        Samples are kept up to the first point whose running cost is below this.
    warm_start_rtol
        Relative tolerance of the LQR warm-start simulation; its steps make the first mesh.
    initial_layer_step, initial_layer_growth
        Indirect only: the geometric mesh layer at ``t = 0`` that damps stiff modes
        (:func:`~src.data.collocation.initial_layer`); ``None`` takes the problem's
        ``initial_layer_step`` (1e-6 Burgers, none for Van der Pol), ``0`` turns it off.
    intervals, degree, horizon_direct, first_interval
        Direct only: mesh intervals ``N``, Radau degree, the fixed horizon, and the first
        interval of the geometric mesh as a multiple of ``1/N``.
    """

    method: str = "indirect"
    backend: str = "riccati"
    tol: float | None = None
    max_nodes: int = 1500
    horizon_initial: float | None = None
    horizon_max: float | None = None
    horizon_factor: float = 1.2
    steady_tol: float = 1e-5
    cut_tol: float = 1e-5
    warm_start_rtol: float = 1e-4
    initial_layer_step: float | None = None
    initial_layer_growth: float = 1.5
    intervals: int = 60
    degree: int = 3
    horizon_direct: float = 60.0
    first_interval: float = 1.0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(
                f"unknown solver method {self.method!r}; available: {', '.join(METHODS)}"
            )
        if self.backend not in INDIRECT_BACKENDS:
            raise ValueError(
                f"unknown indirect backend {self.backend!r}; "
                f"available: {', '.join(INDIRECT_BACKENDS)}"
            )
        if self.tol is not None and not (1e-10 <= self.tol < 1.0):
            raise ValueError(
                f"solver tol={self.tol:g} is infeasible: collocation residuals are relative, so it "
                "must lie in [1e-10, 1) (round-off floors it near 1e-12)"
            )
        if self.max_nodes < 10:
            raise ValueError(f"max_nodes must be at least 10, got {self.max_nodes}")
        if self.horizon_factor <= 1.0:
            raise ValueError(f"horizon_factor must exceed 1, got {self.horizon_factor}")
        if self.initial_layer_step is not None and self.initial_layer_step < 0:
            raise ValueError(f"initial_layer_step must be >= 0, got {self.initial_layer_step}")
        if self.initial_layer_growth <= 1.0:
            raise ValueError(f"initial_layer_growth must exceed 1, got {self.initial_layer_growth}")
        if self.intervals < 1 or self.degree < 1:
            raise ValueError("direct collocation needs intervals >= 1 and degree >= 1")

    @classmethod
    def from_dict(cls, params: dict[str, Any]) -> SolverSettings:
        """Build from a plain mapping (a Hydra group), refusing unknown keys."""
        return settings_from_dict(cls, params, "solver")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class TrajectorySolver(Protocol):
    """Solves the open-loop OCP from one initial condition."""

    def solve(self, x0: np.ndarray) -> Trajectory:
        """Return an accepted trajectory or raise ``BVPFailure``."""


def make_solver(
    problem: OptimalControlProblem, lqr: LQR, settings: SolverSettings
) -> TrajectorySolver:
    """The solver that ``settings.method`` names.

    Also keeps freed arrays in the heap (:func:`src.runtime.reuse_freed_memory`): the
    solvers allocate and free megabytes of Newton matrices per iteration.
    """
    reuse_freed_memory()
    if settings.method == "indirect":
        from src.data.indirect import IndirectSolver

        return IndirectSolver(problem, lqr, settings)
    from src.data.direct import DirectSolver

    return DirectSolver(problem, lqr, settings)
