"""What a closed-loop simulation returns: one result type for every way of running the loop.

A :class:`Simulation` says, per initial condition, where and when the trajectory stopped, why
(:class:`~src.simulation.events.Status`) and what it cost, with the work it took
(:class:`SimulationStats`) and, when asked for, the trajectories themselves. The sampled-data
loop adds how the trajectory settled (``tail_norm``, ``settling_time``) and its states at the
sampling instants; the continuous loop leaves those ``None``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from src.problems.base import OptimalControlProblem
from src.simulation.events import Status


@dataclass
class SimulatedTrajectory:
    """A recorded closed-loop trajectory: accepted steps ``t``, states ``x``, controls ``u``."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    cost: np.ndarray


@dataclass
class SimulationStats:
    """The work of a simulation: accepted integrator steps per initial condition, sampling
    intervals per initial condition (the sampled-data loop; ``None`` otherwise), seconds."""

    n_steps: np.ndarray
    seconds: float
    n_samples: np.ndarray | None = None


@dataclass
class Simulation:
    """Per initial condition: where and when it stopped, why, and what it cost.

    Sampled-data loop only: ``tail_norm`` is the largest ``‖x_k - x_f‖`` at the sampling
    instants of the last ``tail`` fraction of ``[0, t_final]`` (the ultimate bound of a noisy
    loop; the final norm for a trajectory that stopped before it); ``settling_time`` the last
    sampling instant at which ``‖x_k - x_f‖ > settle_fraction ‖x0 - x_f‖`` (0 if none);
    ``samples`` the states ``(t_k, x_k)`` at the sampling instants, when recorded.
    """

    x0: np.ndarray
    x_final: np.ndarray
    t_final: np.ndarray
    cost: np.ndarray
    final_norm: np.ndarray
    status: np.ndarray
    stats: SimulationStats
    trajectories: list[SimulatedTrajectory] | None = None
    tail_norm: np.ndarray | None = None
    settling_time: np.ndarray | None = None
    samples: list[tuple[float, np.ndarray]] | None = field(default=None, repr=False)

    @property
    def converged(self) -> np.ndarray:
        """Reached ``‖f‖ < f_tol`` (a steady state, not necessarily ``x_f``)."""
        return self.status == Status.CONVERGED

    @property
    def diverged(self) -> np.ndarray:
        """Left the divergence ball, or the integration broke down on non-finite values."""
        return self.status == Status.DIVERGED


def initial_states(x0: np.ndarray, n_states: int) -> np.ndarray:
    """``x0`` as a float64 ``(N, n_states)`` array of finite initial conditions, ``N >= 1``."""
    x0 = np.array(x0, dtype=np.float64, ndmin=2)
    if x0.ndim != 2 or x0.shape[1] != n_states or x0.shape[0] == 0:
        raise ValueError(
            f"initial conditions must have shape (N, {n_states}) with N >= 1, got {x0.shape}"
        )
    if not np.isfinite(x0).all():
        raise ValueError("initial conditions must be finite")
    return x0


def final_norms(problem: OptimalControlProblem, x_final: np.ndarray) -> np.ndarray:
    """``‖x - x_f‖`` of the final states, ``∞`` where it is not finite (a blown-up state)."""
    with np.errstate(all="ignore"):
        norm = problem.norm(x_final)
    return np.where(np.isfinite(norm), norm, np.inf)
