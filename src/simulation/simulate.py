"""Closed-loop simulation from a batch of initial conditions (protocol §4.3).

Each trajectory runs until the closed loop reaches a steady state, ``‖f(x, û(x))‖₂ < f_tol``
(default ``1e-5``; the Euclidean norm of the vector field), or ``t = t_final`` (150), or its
state leaves the ball ``‖x - x_f‖ ≤ divergence_norm`` (default 100, about 80 times the Monte
Carlo radius; the problem's norm), whichever comes first: the events of
:mod:`src.simulation.events`, shared by both simulators. The steady-state time is located
inside the step where it happens (dense output and a root finder), so the final state and the
accumulated cost do not depend on the integrator's step sizes and two integrators can be
compared on them.

:func:`simulate` runs the batched integrator (:class:`~src.simulation.radau.BatchedRadau` over
all initial conditions at once); :func:`simulate_reference`, the validation path, scipy's Radau
at tight tolerances one trajectory at a time. Both are the one driver of
:mod:`src.simulation.driver` with another integrator; both return a
:class:`~src.simulation.solution.Simulation` and never raise on an unstable controller: a
blow-up is a result.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from src.settings import check_fields, require
from src.simulation.closed_loop import ClosedLoop
from src.simulation.driver import LoopState, SaveAt, StepEvents, integrate
from src.simulation.events import LeavesBall, Status, SteadyState
from src.simulation.radau import BatchedRadau
from src.simulation.scipy_radau import ScipyRadau
from src.simulation.solution import (
    SimulatedTrajectory,
    Simulation,
    SimulationStats,
    final_norms,
    initial_states,
)


@dataclass(frozen=True)
class SimulationSettings:
    """Stopping rules (protocol §4.3) and integrator tolerances of the batched simulator.

    ``rtol``, ``atol`` hold until ``t = loose_after``; a trajectory still running then has
    not reached its steady state in the time every stable controller needs, and continues to
    ``t_final`` at ``loose_rtol``, ``loose_atol`` (``loose_after >= t_final``: never). The
    defaults come from the convergence study of docs/closed-loop-tests.md.
    ``max_steps`` counts per stretch of one tolerance.
    """

    config_path: ClassVar[str] = "eval.simulation"

    t_final: float = 150.0
    f_tol: float = 1e-5
    divergence_norm: float = 100.0
    rtol: float = 1e-5
    atol: float = 1e-7
    loose_after: float = 60.0
    loose_rtol: float = 1e-4
    loose_atol: float = 1e-6
    max_steps: int = 100_000

    def __post_init__(self) -> None:
        check_fields(self)
        positive = ("t_final", "f_tol", "divergence_norm", "rtol", "atol", "loose_after",
                    "loose_rtol", "loose_atol")  # fmt: skip
        for name in positive:
            require(getattr(self, name) > 0, self, name, "must be positive")
        for name in ("rtol", "loose_rtol"):
            require(getattr(self, name) < 1, self, name, "must be below 1")
        require(self.max_steps >= 1, self, "max_steps", "must be at least 1")

    def events(self) -> tuple[LeavesBall, SteadyState]:
        """The stopping rules, in the order they are checked (leaving the ball first)."""
        return LeavesBall(self.divergence_norm), SteadyState(self.f_tol)

    def segments(self) -> list[tuple[float, float, float, float]]:
        """``(t_start, t_end, rtol, atol)`` of each stretch of one tolerance."""
        if self.loose_after >= self.t_final:
            return [(0.0, self.t_final, self.rtol, self.atol)]
        return [
            (0.0, self.loose_after, self.rtol, self.atol),
            (self.loose_after, self.t_final, self.loose_rtol, self.loose_atol),
        ]


#: The reference path's tolerances: tight, the figure the batched simulator is checked against.
REFERENCE_RTOL, REFERENCE_ATOL = 1e-10, 1e-12


def simulate(
    closed_loop: ClosedLoop,
    x0: np.ndarray,
    settings: SimulationSettings | None = None,
    record: bool = False,
    dense_points: int = 1,
) -> Simulation:
    """Simulate the closed loop from every row of ``x0`` at once (batched Radau IIA), one
    stretch of :meth:`SimulationSettings.segments` after the other.

    ``record`` keeps each trajectory's accepted steps (for plots), each step as
    ``dense_points`` points evenly spaced in it (:class:`~src.simulation.driver.SaveAt`).
    """
    save = SaveAt(steps=record, dense_points=dense_points)
    s = settings or SimulationSettings()

    def radau(t_start, z, t_end, rtol, atol):
        return BatchedRadau(
            closed_loop.augmented, closed_loop.augmented_jacobian, t_start, z, t_end,
            rtol=rtol, atol=atol, max_steps=s.max_steps,
        )  # fmt: skip

    return _run(closed_loop, x0, s, s.segments(), radau, save)


def simulate_reference(
    closed_loop: ClosedLoop,
    x0: np.ndarray,
    settings: SimulationSettings | None = None,
    rtol: float = REFERENCE_RTOL,
    atol: float = REFERENCE_ATOL,
    record: bool = False,
) -> Simulation:
    """The validation path: scipy's Radau (exact Jacobian, one solver per initial condition,
    :class:`~src.simulation.scipy_radau.ScipyRadau`) under the same driver and stopping rules
    as :func:`simulate`, over the whole ``[0, t_final]`` at ``rtol``, ``atol`` (the settings'
    tolerances are not used)."""
    s = settings or SimulationSettings()

    def scipy_radau(t_start, z, t_end, rtol, atol):
        return ScipyRadau(
            closed_loop.augmented, closed_loop.augmented_jacobian, t_start, z, t_end, rtol, atol
        )

    return _run(closed_loop, x0, s, [(0.0, s.t_final, rtol, atol)], scipy_radau, SaveAt(record))


def _run(closed_loop, x0, s: SimulationSettings, segments, make_integrator, save) -> Simulation:
    """The continuous loop: the driver over each stretch, with the trajectories that reached
    its end handed on to the next."""
    start = time.perf_counter()
    x0 = initial_states(x0, closed_loop.n_states)
    loop = LoopState.start(np.hstack([x0, np.zeros((x0.shape[0], 1))]), Status.FAILED, save)
    events = StepEvents.start(closed_loop, s.events(), x0)
    # a steady state at t = 0 is not integrated at all (nor is a NaN control there)
    loop.status[events.v_last < 0] = events.steady.status
    running = np.flatnonzero(events.v_last >= 0)
    for t_start, t_end, rtol, atol in segments:
        if running.size == 0:
            break
        integrator = make_integrator(t_start, loop.z[running], t_end, rtol, atol)
        integrate(integrator, loop, running, events, save)
        last = t_end >= s.t_final
        running = np.sort(running[integrator.state.index]) if not last else running[:0]
    n = closed_loop.n_states
    trajectories = None
    if loop.records is not None:
        trajectories = [_trajectory(closed_loop, record) for record in loop.records]
    return Simulation(
        x0=x0,
        x_final=loop.z[:, :n],
        t_final=loop.t,
        cost=loop.z[:, n],
        final_norm=final_norms(closed_loop.problem, loop.z[:, :n]),
        status=loop.status.astype(str),
        stats=SimulationStats(loop.n_steps, time.perf_counter() - start),
        trajectories=trajectories,
    )


def _trajectory(closed_loop: ClosedLoop, record) -> SimulatedTrajectory:
    n = closed_loop.n_states
    t = np.array([r[0] for r in record])
    z = np.array([r[1] for r in record])
    with np.errstate(all="ignore"):
        u = closed_loop.control(t, z[:, :n])
    return SimulatedTrajectory(t, z[:, :n], u, z[:, n])
