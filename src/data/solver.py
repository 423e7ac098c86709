"""Open-loop optimal control solvers behind one interface (protocol §2).

``make_solver(problem, lqr, settings)`` returns an object whose ``solve(x0)`` gives an accepted
:class:`~src.data.trajectory.Trajectory` or raises :class:`~src.data.trajectory.BVPFailure`.
Two methods, each with its own settings type (so a dataset's key holds only the settings of
the method that solved it):

- ``indirect`` (default, the paper's; :class:`~src.data.indirect.IndirectSettings`): the
  Pontryagin BVP by collocation with residual control, mesh refinement and horizon
  continuation, from the LQR warm start;
- ``direct`` (:class:`~src.data.direct.DirectSettings`): Radau collocation of the OCP solved
  by IPOPT through CasADi, costates from the multipliers of the collocation equations.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from src.control.lqr import LQR
from src.data.direct import DirectSettings, DirectSolver
from src.data.indirect import IndirectSettings, IndirectSolver
from src.data.trajectory import Trajectory
from src.problems.base import OptimalControlProblem
from src.settings import setting_error, settings_from_dict

#: The settings of a trajectory solver (one type per method).
SolverSettings = IndirectSettings | DirectSettings
#: method name -> its settings type.
METHODS: dict[str, type[IndirectSettings] | type[DirectSettings]] = {
    IndirectSettings.method: IndirectSettings,
    DirectSettings.method: DirectSettings,
}


def solver_settings_from_dict(params: Mapping[str, Any]) -> SolverSettings:
    """The settings of the method ``params["method"]`` names (default ``indirect``), from a
    plain mapping (the Hydra ``solver`` group); keys of another method are refused."""
    params = dict(params)
    method = params.pop("method", IndirectSettings.method)
    if method not in METHODS:
        raise setting_error("solver.method", f"must be one of {', '.join(METHODS)}, got {method!r}")
    return settings_from_dict(METHODS[method], params, f"{method} solver")


class TrajectorySolver(Protocol):
    """Solves the open-loop OCP from one initial condition."""

    def solve(self, x0: np.ndarray, guess: Trajectory | None = None) -> Trajectory:
        """Return an accepted trajectory or raise ``BVPFailure``; ``guess``, a solved
        trajectory from a nearby initial condition, may start the solve."""


def check_method(problem: OptimalControlProblem, settings: SolverSettings) -> None:
    """Refuse a method that cannot solve ``problem``: the direct one transcribes the problem's
    symbolic dynamics, which not every problem writes (the satellite does not)."""
    written = type(problem).symbolic_dynamics is not OptimalControlProblem.symbolic_dynamics
    if isinstance(settings, DirectSettings) and not written:
        raise setting_error(
            "solver.method",
            f"{problem.name} has no symbolic dynamics for the direct method; use solver=indirect",
        )


def make_solver(
    problem: OptimalControlProblem, lqr: LQR, settings: SolverSettings
) -> TrajectorySolver:
    """The solver of ``settings``' method."""
    if isinstance(settings, IndirectSettings):
        return IndirectSolver(problem, lqr, settings)
    if isinstance(settings, DirectSettings):
        return DirectSolver(problem, lqr, settings)
    raise TypeError(f"not solver settings: {type(settings).__name__}")
