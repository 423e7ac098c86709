"""The stopping rules of a closed-loop simulation (protocol §4.3) and what a trajectory ends as.

A rule is a small event value: a function of the time and the state (and of the closed-loop
vector field there, where the caller has it) that becomes negative when the rule is met, and
the :class:`Status` a trajectory stopped by it ends with. The driver
(:mod:`src.simulation.driver`) checks them at every accepted step of whichever integrator and
locates a steady state's time inside its step (a divergence keeps the step's end). The time
limit is not an event: it is the end of the integration.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import ClassVar

import numpy as np

from src.simulation.closed_loop import ClosedLoop


class Status(StrEnum):
    """How a simulated trajectory ended."""

    #: ``‖f(x, û(x))‖₂ < f_tol``: a steady state (not necessarily ``x_f``).
    CONVERGED = "converged"
    #: Still moving at ``t = t_final``.
    TIME_LIMIT = "time_limit"
    #: Left the ball ``‖x - x_f‖ ≤ divergence_norm``, or the state stopped being finite.
    DIVERGED = "diverged"
    #: The integrator broke down (step size underflow, the step limit, a NaN control).
    FAILED = "failed"
    #: Ended with the others once one trajectory of the set diverged or failed (a verdict on
    #: the whole set is decided then; :func:`~src.simulation.sampled_data.simulate_sampled`).
    STOPPED = "stopped"


@dataclass(frozen=True)
class SteadyState:
    """``‖f(x, û(x))‖₂ - f_tol``: met at a steady state, whose time is located in the step."""

    f_tol: float
    status: ClassVar[Status] = Status.CONVERGED

    def value(
        self, closed_loop: ClosedLoop, t: np.ndarray, x: np.ndarray, f: np.ndarray | None = None
    ) -> np.ndarray:
        """``(A,)`` at the states ``x`` ``(A, n)``; ``f``: their vector field, if known."""
        if f is None:
            f = field(closed_loop, t, x)
        with np.errstate(all="ignore"):
            return np.linalg.norm(f, axis=1) - self.f_tol

    @property
    def scale(self) -> float:
        """The size of the value near its root (the root finder's tolerance is relative to it)."""
        return self.f_tol


@dataclass(frozen=True)
class LeavesBall:
    """``radius - ‖x - x_f‖`` (``-∞`` for a non-finite state): met when the trajectory leaves
    the ball. The step's end is taken: past the bound, the final norm only says "diverged"."""

    radius: float
    status: ClassVar[Status] = Status.DIVERGED

    def value(
        self, closed_loop: ClosedLoop, t: np.ndarray, x: np.ndarray, f: np.ndarray | None = None
    ) -> np.ndarray:
        with np.errstate(all="ignore"):
            norm = closed_loop.problem.norm(np.where(np.isfinite(x), x, np.inf))
        return self.radius - np.where(np.isfinite(norm), norm, np.inf)


Event = SteadyState | LeavesBall


def field(closed_loop: ClosedLoop, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The closed-loop vector field at ``x`` (non-finite values let through, not raised)."""
    with np.errstate(all="ignore"):
        return closed_loop.dynamics(t, x)
