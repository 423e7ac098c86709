"""Closed-loop simulation from a batch of initial conditions (protocol §4.3).

Each trajectory runs until the closed loop reaches a steady state, ``‖f(x, û(x))‖₂ < f_tol``
(default ``1e-5``; the Euclidean norm of the vector field), or ``t = t_final`` (150), or its
state leaves the ball ``‖x - x_f‖ ≤ divergence_norm`` (default 100, about 80 times the Monte
Carlo radius; the problem's norm), whichever comes first: the events of
:mod:`src.simulation.events`, shared by both simulators. The steady-state time is located
inside the step where it happens (dense output and a root finder), so the final state and the
accumulated cost do not depend on the integrator's step sizes and two integrators can be
compared on them.

:func:`simulate` is the batched integrator (:class:`~src.simulation.radau.BatchedRadau` over all
initial conditions at once); :func:`simulate_reference` is the validation path, scipy's
``solve_ivp`` (Radau, tight tolerances, events) one trajectory at a time. Both return a
:class:`Simulation` and never raise on an unstable controller: a blow-up is a result.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.integrate import solve_ivp

from src.problems.base import OptimalControlProblem
from src.settings import check_fields, require
from src.simulation.closed_loop import ClosedLoop
from src.simulation.events import LeavesBall, Status, SteadyState, ivp_event
from src.simulation.radau import BatchedRadau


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


@dataclass
class SimulatedTrajectory:
    """A recorded closed-loop trajectory: accepted steps ``t``, states ``x``, controls ``u``."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    cost: np.ndarray


@dataclass
class Simulation:
    """Per initial condition: where and when it stopped, why, and what it cost."""

    x0: np.ndarray
    x_final: np.ndarray
    t_final: np.ndarray
    cost: np.ndarray
    final_norm: np.ndarray
    status: np.ndarray
    n_steps: np.ndarray
    seconds: float
    trajectories: list[SimulatedTrajectory] | None = None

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


def _locate(
    integrator: BatchedRadau,
    closed_loop: ClosedLoop,
    event: SteadyState,
    which: np.ndarray,
    v_old: np.ndarray,
    v_new: np.ndarray,
) -> np.ndarray:
    """Times inside the last step of the trajectories ``which`` where ``event``'s value
    crosses zero, from ``v_old`` (step start) and ``v_new`` (step end), by Illinois regula
    falsi on the dense output."""
    n, st = closed_loop.n_states, integrator.state
    a, b = st.t_old[which].copy(), st.t[which].copy()
    ga, gb = v_old, v_new
    side = np.zeros(which.size, dtype=int)
    for _ in range(40):
        width = b - a
        if np.all(width <= 1e-13 * np.maximum(np.abs(b), 1.0)):
            break
        m = b - gb * width / (gb - ga)
        m = np.where(np.isfinite(m) & (m > a) & (m < b), m, 0.5 * (a + b))
        x = integrator.dense(which, m)[:, :n]
        gm = event.value(closed_loop, m, x)
        left = gm * ga > 0  # same sign as a: the root is right of m
        a, ga = np.where(left, m, a), np.where(left, gm, ga)
        b, gb = np.where(left, b, m), np.where(left, gb, gm)
        # Illinois: halve the stale end's value when the same end survives twice.
        gb = np.where(left & (side == 1), 0.5 * gb, gb)
        ga = np.where(~left & (side == -1), 0.5 * ga, ga)
        side = np.where(left, 1, -1)
        if np.all(np.abs(gm) <= 1e-9 * event.scale):
            break
    return b


def simulate(
    closed_loop: ClosedLoop,
    x0: np.ndarray,
    settings: SimulationSettings | None = None,
    record: bool = False,
    dense_points: int = 1,
) -> Simulation:
    """Simulate the closed loop from every row of ``x0`` at once (batched Radau IIA).

    ``record`` keeps each trajectory's accepted steps (for plots), each step as
    ``dense_points`` points evenly spaced in it (the collocation polynomial's dense output;
    the last is the step's end), so a plot is resolved in time however long the steps.
    """
    if isinstance(dense_points, bool) or not isinstance(dense_points, int) or dense_points < 1:
        raise ValueError(f"dense_points: must be a positive integer, got {dense_points!r}")
    s = settings or SimulationSettings()
    leaves, steady = s.events()
    start = time.perf_counter()
    x0 = initial_states(x0, closed_loop.n_states)
    n, B = closed_loop.n_states, x0.shape[0]
    z0 = np.hstack([x0, np.zeros((B, 1))])
    z_final, t_final = z0.copy(), np.zeros(B)
    status = np.full(B, Status.FAILED, dtype=object)
    n_steps = np.zeros(B, dtype=np.int64)
    records = [[(0.0, z0[i])] for i in range(B)] if record else None

    # the steady-state event's value at each IC's last accepted point: at t = 0 it decides
    # which ICs are integrated at all; then it is the left end of the bracket _locate searches
    v_last = steady.value(closed_loop, np.zeros(B), x0)
    status[v_last < 0] = steady.status
    running = np.flatnonzero(v_last >= 0)  # the ICs still integrated, numbered in the batch
    for t_start, t_end, rtol, atol in s.segments():
        if running.size == 0:
            break
        integrator = BatchedRadau(
            closed_loop.augmented,
            closed_loop.augmented_jacobian,
            t_start,
            z_final[running],
            t_end,
            rtol=rtol,
            atol=atol,
            max_steps=s.max_steps,
        )
        last = t_end >= s.t_final
        batch_index, steps_before = running, n_steps[running].copy()
        handed_over = []
        while integrator.n_active:
            accepted, failed = integrator.step()
            st = integrator.state
            idx = batch_index[st.index]
            done = failed.copy()
            status[idx[failed]] = Status.FAILED
            acc = np.flatnonzero(accepted)
            if acc.size:
                z, t = st.y[acc], st.t[acc]
                x, f = z[:, :n], st.f[acc, :n]
                v_new = steady.value(closed_loop, t, x, f)
                broken = ~np.isfinite(z).all(axis=1) | ~np.isfinite(v_new)
                blown = broken | (leaves.value(closed_loop, t, x, f) < 0)
                met = ~blown & (v_new < 0)
                at_end = ~blown & ~met & (t >= t_end)
                if records is not None:
                    _record_steps(records, integrator, idx, acc[~met], dense_points)
                if met.any():
                    which = acc[met]
                    t_hit = _locate(
                        integrator, closed_loop, steady, which, v_last[idx[which]], v_new[met]
                    )
                    z_hit = integrator.dense(which, t_hit)
                    z_final[idx[which]], t_final[idx[which]] = z_hit, t_hit
                    status[idx[which]] = steady.status
                    if records is not None:
                        for k, i in enumerate(idx[which]):
                            records[i].append((t_hit[k], z_hit[k]))
                for mask, label in ((blown, leaves.status), (at_end, Status.TIME_LIMIT)):
                    which = acc[mask]
                    z_final[idx[which]], t_final[idx[which]] = z[mask], st.t[which]
                    status[idx[which]] = label
                if not last:
                    handed_over.append(idx[acc[at_end]])
                v_last[idx[acc]] = v_new
                done[acc[blown | met | at_end]] = True
            for i in np.flatnonzero(failed):
                z_final[idx[i]], t_final[idx[i]] = st.y[i], st.t[i]
            n_steps[idx] = steps_before[st.index] + st.n_steps
            integrator.remove(done)
        running = np.sort(np.concatenate([np.zeros(0, dtype=np.int64), *handed_over]))
    return _result(
        closed_loop, x0, z_final, t_final, status, n_steps, time.perf_counter() - start, records
    )


def _record_steps(records, integrator, idx, rows, points: int) -> None:
    """Append the last accepted step of the integrator's ``rows`` to their records, as
    ``points`` points of its dense output (the last one the step's end itself)."""
    if rows.size == 0:
        return
    st = integrator.state
    t_old, h = st.t_old[rows], st.h_step[rows]
    inside = [integrator.dense(rows, t_old + h * (j / points)) for j in range(1, points)]
    for k, row in enumerate(rows):
        trajectory = records[idx[row]]
        for j, z_inside in enumerate(inside, start=1):
            trajectory.append((t_old[k] + h[k] * (j / points), z_inside[k]))
        trajectory.append((st.t[row], st.y[row].copy()))  # y is updated in place


def _result(closed_loop, x0, z_final, t_final, status, n_steps, seconds, records) -> Simulation:
    n = closed_loop.n_states
    x_final = z_final[:, :n]
    final_norm = final_norms(closed_loop.problem, x_final)
    trajectories = None
    if records is not None:
        trajectories = []
        for rec in records:
            t = np.array([r[0] for r in rec])
            z = np.array([r[1] for r in rec])
            x = z[:, :n]
            with np.errstate(all="ignore"):
                u = closed_loop.control(t, x)
            trajectories.append(SimulatedTrajectory(t, x, u, z[:, n]))
    return Simulation(
        x0=x0,
        x_final=x_final,
        t_final=t_final,
        cost=z_final[:, n],
        final_norm=final_norm,
        status=status.astype(str),
        n_steps=n_steps,
        seconds=seconds,
        trajectories=trajectories,
    )


def simulate_reference(
    closed_loop: ClosedLoop,
    x0: np.ndarray,
    settings: SimulationSettings | None = None,
    rtol: float = REFERENCE_RTOL,
    atol: float = REFERENCE_ATOL,
    record: bool = False,
) -> Simulation:
    """The validation path: ``solve_ivp`` (Radau, exact Jacobian) per initial condition, the
    stopping rules as terminal events. Same stopping rules as :func:`simulate`;
    ``settings.rtol/atol`` are ignored in favour of ``rtol``, ``atol``."""
    s = settings or SimulationSettings()
    leaves, steady = s.events()
    start = time.perf_counter()
    x0 = initial_states(x0, closed_loop.n_states)
    n, B = closed_loop.n_states, x0.shape[0]
    z_final = np.hstack([x0, np.zeros((B, 1))])
    t_final = np.zeros(B)
    status = np.full(B, Status.FAILED, dtype=object)
    n_steps = np.zeros(B, dtype=np.int64)
    records = [] if record else None

    def rhs(t, z):
        return closed_loop.augmented(np.array([t]), z[None, :])[0]

    def jac(t, z):
        return closed_loop.augmented_jacobian(np.array([t]), z[None, :])[0]

    events = (ivp_event(steady, closed_loop, n), ivp_event(leaves, closed_loop, n))
    for i in range(B):
        z0 = z_final[i].copy()
        if events[0](0.0, z0) < 0:
            status[i] = steady.status
            if records is not None:
                records.append([(0.0, z0)])
            continue
        with np.errstate(all="ignore"):
            sol = solve_ivp(
                rhs,
                (0.0, s.t_final),
                z0,
                method="Radau",
                jac=jac,
                rtol=rtol,
                atol=atol,
                events=events,
            )
        n_steps[i] = sol.t.size - 1
        if sol.status == 1 and sol.t_events[0].size:
            status[i], t_final[i], z_final[i] = (
                steady.status,
                sol.t_events[0][0],
                sol.y_events[0][0],
            )
        elif sol.status == 1:
            status[i], t_final[i], z_final[i] = (
                leaves.status,
                sol.t_events[1][0],
                sol.y_events[1][0],
            )
        elif sol.status == 0:
            status[i], t_final[i], z_final[i] = Status.TIME_LIMIT, sol.t[-1], sol.y[:, -1]
        else:
            last = sol.y[:, -1]
            status[i] = Status.DIVERGED if not np.isfinite(last).all() else Status.FAILED
            t_final[i], z_final[i] = sol.t[-1], last
        if records is not None:
            records.append(list(zip(sol.t, sol.y.T, strict=True)))
    return _result(
        closed_loop, x0, z_final, t_final, status, n_steps, time.perf_counter() - start, records
    )
